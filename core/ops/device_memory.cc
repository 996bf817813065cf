// CUDA allocator statistics through c10 (the same calls in LibTorch 1.13 and 2.x), /proc for the CPU side.
#include "core/ops/device_memory.h"

#include <cstdio>
#include <fstream>
#include <mutex>
#include <regex>
#include <sstream>

#include "common/metrics.h"

#ifdef D3FLOW_HAVE_CUDA
#include <ATen/ATen.h>
#include <ATen/cuda/CUDAContext.h>
#include <c10/cuda/CUDACachingAllocator.h>
#include <c10/cuda/CUDAFunctions.h>
#endif

namespace d3flow {
namespace ops {
namespace {

int64_t ProcStatusKb(const std::string& key) {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind(key, 0) == 0) {
      std::istringstream s(line.substr(key.size()));
      int64_t kb = 0;
      s >> kb;
      return kb;
    }
  }
  return 0;
}

int Index(const c10::Device& d) { return d.has_index() ? d.index() : 0; }

bool DeviceVisible(int device) {
#ifdef D3FLOW_HAVE_CUDA
  if (device < 0 || device >= int(c10::cuda::device_count())) return false;
  // The caching allocator is created with the first CUDA tensor; before that its statistics calls throw "Invalid
  // device argument" (LibTorch 2.11: profile_cuda_test's first stage ran before any allocation). One tiny tensor
  // the first time creates it, in both LibTorch versions.
  static std::once_flag once;
  std::call_once(once, [] { (void)at::empty({1}, at::TensorOptions().device(at::kCUDA)); });
  return true;
#else
  (void)device;
  return false;
#endif
}

}  // namespace

bool CudaMemoryStatsBuilt() {
#ifdef D3FLOW_HAVE_CUDA
  return true;
#else
  return false;
#endif
}

CudaMemoryStats CudaMemory(int device) {
  CudaMemoryStats s;
#ifdef D3FLOW_HAVE_CUDA
  if (!DeviceVisible(device)) return s;
  const auto st = c10::cuda::CUDACachingAllocator::getDeviceStats(device);
  constexpr size_t kAggregate = 0;  // StatType::AGGREGATE
  s.allocated = st.allocated_bytes[kAggregate].current;
  s.allocated_peak = st.allocated_bytes[kAggregate].peak;
  s.reserved = st.reserved_bytes[kAggregate].current;
  s.reserved_peak = st.reserved_bytes[kAggregate].peak;
#else
  (void)device;
#endif
  return s;
}

void ResetCudaPeak(int device) {
#ifdef D3FLOW_HAVE_CUDA
  if (DeviceVisible(device)) c10::cuda::CUDACachingAllocator::resetPeakStats(device);
#else
  (void)device;
#endif
}

std::string CudaDeviceName(int device) {
#ifdef D3FLOW_HAVE_CUDA
  if (DeviceVisible(device)) return at::cuda::getDeviceProperties(device)->name;
#else
  (void)device;
#endif
  return "";
}

void ResetPeakMemory(const c10::Device& device) {
  if (device.is_cuda()) {
    ResetCudaPeak(Index(device));
    return;
  }
  std::ofstream f("/proc/self/clear_refs");  // "5": reset the peak resident set (VmHWM) to the current one
  f << "5";
}

int64_t PeakMemoryBytes(const c10::Device& device) {
  if (device.is_cuda()) return CudaMemory(Index(device)).allocated_peak;
  return ProcStatusKb("VmHWM:") * 1024;
}

int64_t CurrentMemoryBytes(const c10::Device& device) {
  if (device.is_cuda()) return CudaMemory(Index(device)).allocated;
  return ProcStatusKb("VmRSS:") * 1024;
}

bool IsOutOfMemory(const c10::Error& e) {
  // c10::OutOfMemoryError exists in both 1.13 (c10/util/Exception.h) and 2.x; the message test covers the CPU
  // allocator (a plain c10::Error in both) and allocators that throw a plain c10::Error.
  if (dynamic_cast<const c10::OutOfMemoryError*>(&e) != nullptr) return true;
  const std::string& m = e.msg();
  for (const char* text : {"CUDA out of memory", "not enough memory", "can't allocate memory"}) {
    if (m.find(text) != std::string::npos) return true;
  }
  return false;
}

std::string OutOfMemoryRequest(const std::string& message) {
  std::smatch m;
  static const std::regex kCpu("tried to allocate ([0-9]+) bytes");
  if (std::regex_search(message, m, kCpu)) {
    char gib[64];
    std::snprintf(gib, sizeof(gib), " (%.2f GiB)", std::stod(m[1].str()) / 1073741824.0);
    return m[1].str() + " bytes" + gib;
  }
  static const std::regex kCuda("[Tt]ried to allocate ([0-9.]+ ?[KMGTP]?i?B)");
  if (std::regex_search(message, m, kCuda)) return m[1].str();
  return "";
}

void EmptyCudaCache() {
#ifdef D3FLOW_HAVE_CUDA
  if (DeviceVisible(0)) c10::cuda::CUDACachingAllocator::emptyCache();
#endif
}

bool RegisterGpuMetrics(metrics::Registry* registry, int device) {
  if (registry == nullptr || !DeviceVisible(device)) return false;
  const metrics::Labels dev{{"device", std::to_string(device)}};
  metrics::Gauge* alloc = registry->GetGauge("d3flow_gpu_memory_allocated_bytes",
                                             "GPU memory held by tensors (CUDA caching allocator)", dev);
  metrics::Gauge* peak = registry->GetGauge("d3flow_gpu_memory_allocated_peak_bytes",
                                            "Peak GPU memory held by tensors since start or the last reset", dev);
  metrics::Gauge* reserved = registry->GetGauge("d3flow_gpu_memory_reserved_bytes",
                                                "GPU memory reserved by the CUDA caching allocator", dev);
  registry->GetGauge("d3flow_gpu_info", "The GPU this process uses (value 1)",
                     {{"device", std::to_string(device)}, {"name", CudaDeviceName(device)}})
      ->Set(1);
  registry->AddCollector("d3flow_gpu_memory/" + std::to_string(device), [=] {
    const CudaMemoryStats s = CudaMemory(device);
    alloc->Set(double(s.allocated));
    peak->Set(double(s.allocated_peak));
    reserved->Set(double(s.reserved));
  });
  return true;
}

at::Tensor HostToDevice(const at::Tensor& t, const c10::Device& device) {
  if (!device.is_cuda() || !t.device().is_cpu()) return t.to(device);
  return t.contiguous().pin_memory().to(device, /*non_blocking=*/true);
}

}  // namespace ops
}  // namespace d3flow
