// Memory probes, in one place: the CUDA caching allocator's statistics and device name (zeros / "" in a build
// without CUDA), the process's peak resident memory, and the d3flow_gpu_* Prometheus series of a CUDA build.
// Everything that reports memory (bench-*, the SLAM's stats, the trainer, the server's /metrics) calls these.
#pragma once

#include <cstdint>
#include <string>

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>
#include <c10/util/Exception.h>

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

// Out of memory, the same test for LibTorch 1.13 and 2.x (the only place that knows the difference): a
// c10::OutOfMemoryError (what the CUDA caching allocator throws in 1.13 and 2.x), or a c10::Error whose message says
// "CUDA out of memory" (older CUDA allocators) or "can't allocate memory" / "not enough memory" (the CPU
// allocator, a plain c10::Error).
bool IsOutOfMemory(const c10::Error& e);
// What the failed allocation asked for, from an out-of-memory message: "2.00 GiB" (CUDA: "Tried to allocate
// 2.00 GiB"), "1099511627776 bytes (1024.00 GiB)" (CPU: "you tried to allocate N bytes"); "" when the message
// does not say.
std::string OutOfMemoryRequest(const std::string& message);
// Gives the CUDA caching allocator's unused cached blocks back to the driver (after an out-of-memory error, so
// the next job starts from a clean pool). No-op in a build without CUDA or without a visible device.
void EmptyCudaCache();

// Registers, on a CUDA build with a visible device, gauges refreshed at every scrape:
//   d3flow_gpu_memory_allocated_bytes, d3flow_gpu_memory_reserved_bytes,
//   d3flow_gpu_memory_allocated_peak_bytes            {device="0"}
//   d3flow_gpu_info{device="0", name="NVIDIA H100 ..."} 1
// Returns whether it registered anything (false on CPU builds / no GPU). Idempotent per registry.
bool RegisterGpuMetrics(metrics::Registry* registry, int device = 0);

// A host tensor on `device` without a host synchronisation: to a CUDA device through pinned memory (PyTorch's
// caching host allocator) with a non-blocking copy, so the host keeps queuing work while the GPU runs (a copy from
// pageable memory waits for the whole stream first). Anything else (already there, a CPU target, a CUDA source) is
// Tensor::to(device). For the small index lists the SLAM builds on the host every update.
at::Tensor HostToDevice(const at::Tensor& t, const c10::Device& device);

}  // namespace ops
}  // namespace d3flow
