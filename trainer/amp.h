// Mixed precision for training: a scoped autocast guard and the --amp option. The only place that touches
// ATen's autocast API, whose C++ form changed between LibTorch 1.13 (per-device functions: set_enabled /
// set_cpu_enabled, set_autocast_gpu_dtype / set_autocast_cpu_dtype) and 2.x (set_autocast_enabled(device, on),
// set_autocast_dtype(device, dtype); the old names are deprecated there).
//
// Autocast state is thread-local: the guard affects the calling thread only, which is where the forward runs.
// Backward needs no autocast (the recorded ops already carry their dtypes), and bf16 needs no gradient scaler
// (its exponent range is fp32's), so there is no GradScaler here; fp16 is deliberately not offered.
#pragma once

#include <string>

#include <c10/core/DeviceType.h>
#include <c10/core/ScalarType.h>

namespace d3flow {
namespace train {

// "--amp": off | bf16 | auto (= off: bf16 was measured slower on an H200 at our training size, see amp.cc). Returns the autocast dtype for `device_type`
// (kBFloat16), or ScalarType::Undefined when off. bf16 on the CPU is allowed (CPU autocast; slow, for tests).
// Throws InvalidArgument on any other value or device type.
c10::ScalarType ResolveAmp(const std::string& amp, c10::DeviceType device_type);

// Enables autocast with `dtype` for `device_type` (CUDA or CPU) on this thread for the guard's lifetime and
// restores the previous state (enabled flag and dtype) afterwards; nesting-aware like Python's torch.autocast
// (the cast cache is cleared when the outermost autocast region ends). dtype kUndefined: a no-op guard.
class AutocastGuard {
 public:
  AutocastGuard(c10::DeviceType device_type, c10::ScalarType dtype);
  ~AutocastGuard();
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  c10::DeviceType device_type_;
  bool active_ = false, prev_enabled_ = false;
  c10::ScalarType prev_dtype_ = c10::ScalarType::Undefined;
};

// Autocast off (every device) on this thread for the guard's lifetime, e.g. around geometry that must stay fp32
// inside an autocast forward (the same mechanism autocast's own fp32 ops use; version-independent).
class AutocastOffGuard {
 public:
  AutocastOffGuard();
  ~AutocastOffGuard();
  AutocastOffGuard(const AutocastOffGuard&) = delete;
  AutocastOffGuard& operator=(const AutocastOffGuard&) = delete;

 private:
  struct Impl;
  Impl* impl_;
};

// The name of an amp dtype for logs and metrics: "bf16" or "off".
std::string AmpName(c10::ScalarType dtype);

}  // namespace train
}  // namespace d3flow
