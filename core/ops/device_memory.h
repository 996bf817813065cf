// Memory probes, in one place: the CUDA caching allocator's statistics and device name (zeros / "" in a build
// without CUDA), the process's peak resident memory, and the d3flow_gpu_* Prometheus series of a CUDA build.
// Everything that reports memory (bench-*, the SLAM's stats, the trainer, the server's /metrics) calls these.
#pragma once

#include <cstdint>
#include <string>

#include <c10/core/Device.h>

namespace d3flow {
namespace metrics {
class Registry;
}
namespace ops {

// Whether this build has CUDA (the statistics below are zeros otherwise).
bool CudaMemoryStatsBuilt();

// The caching allocator's aggregate pool of one device, bytes (peaks since the last ResetCudaPeak).
struct CudaMemoryStats {
  int64_t allocated = 0, allocated_peak = 0;
  int64_t reserved = 0, reserved_peak = 0;
};
CudaMemoryStats CudaMemory(int device);
void ResetCudaPeak(int device);
// "NVIDIA H100 80GB HBM3"; "" without CUDA or when the device does not exist.
std::string CudaDeviceName(int device);

// Peak memory since ResetPeakMemory: the CUDA allocator's peak allocated bytes on a GPU, the process's peak
// resident set (VmHWM, reset through /proc/self/clear_refs) on the CPU.
void ResetPeakMemory(const c10::Device& device);
int64_t PeakMemoryBytes(const c10::Device& device);
inline double PeakMemoryMiB(const c10::Device& device) { return double(PeakMemoryBytes(device)) / 1048576.0; }
// Currently allocated bytes on a GPU; the resident set on the CPU.
int64_t CurrentMemoryBytes(const c10::Device& device);

// Registers, on a CUDA build with a visible device, gauges refreshed at every scrape:
//   d3flow_gpu_memory_allocated_bytes, d3flow_gpu_memory_reserved_bytes,
//   d3flow_gpu_memory_allocated_peak_bytes            {device="0"}
//   d3flow_gpu_info{device="0", name="NVIDIA H100 ..."} 1
// Returns whether it registered anything (false on CPU builds / no GPU). Idempotent per registry.
bool RegisterGpuMetrics(metrics::Registry* registry, int device = 0);

}  // namespace ops
}  // namespace d3flow
