// Mixed precision (autocast) for every layer that runs a network: scoped guards and the SLAM's inference precision
// option. The only place that touches ATen's autocast API, whose C++ form changed between LibTorch 1.13
// (per-device functions: set_enabled / set_cpu_enabled, set_autocast_gpu_dtype / set_autocast_cpu_dtype) and 2.x
// (set_autocast_enabled(device, on), set_autocast_dtype(device, dtype); the old names are deprecated there).
// Users: the trainer (trainer/amp.h: its --amp policy, bf16 only) and the SLAM's network operator
// (core/slam/net_operator.h, SlamOptions::amp: off | fp16 | bf16).
//
// Autocast state is thread-local: a guard affects the calling thread only, which is where the forward runs.
// Backward needs no autocast (the recorded ops already carry their dtypes).
#pragma once

#include <string>

#include <c10/core/DeviceType.h>
#include <c10/core/ScalarType.h>

namespace d3flow {
namespace ops {

// An inference precision by name (SlamOptions::amp; --amp of `d3flow eval` and `bench-slam`): "off" (fp32) ->
// ScalarType::Undefined, "fp16" -> kHalf (CUDA only: LibTorch 1.13's CPU autocast has no fp16), "bf16" ->
// kBFloat16 (CUDA, or CPU autocast: slow, for tests). Throws InvalidArgument naming `field` (e.g. "--amp") for any
// other value, for fp16 on a non-CUDA device and for device types other than CUDA and CPU.
c10::ScalarType ResolveInferenceAmp(const std::string& amp, c10::DeviceType device_type, const std::string& field);

// The name of an autocast dtype: "off" (Undefined), "fp16", "bf16", else "other".
std::string AmpDtypeName(c10::ScalarType dtype);

// Whether autocast is on for `device_type` (CUDA or CPU) on this thread (e.g. the update network's CUDA graphs,
// net::UpdateGraphCache, run eagerly under autocast).
bool AutocastEnabled(c10::DeviceType device_type);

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

}  // namespace ops
}  // namespace d3flow
