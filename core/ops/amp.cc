// Autocast on LibTorch 1.13 and 2.x behind core/ops/amp.h (the version switch lives only here).
#include "core/ops/amp.h"

#include <ATen/autocast_mode.h>
#include <c10/core/DispatchKeySet.h>
#include <c10/core/impl/LocalDispatchKeySet.h>
#include <torch/version.h>

#include "common/error.h"

// 2.4 introduced the device-generic functions (and deprecated the per-device ones).
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
#define D3FLOW_AUTOCAST_DEVICE_GENERIC 1
#endif

namespace d3flow {
namespace ops {

namespace {

bool IsEnabled(c10::DeviceType d) {
#ifdef D3FLOW_AUTOCAST_DEVICE_GENERIC
  return at::autocast::is_autocast_enabled(d);
#else
  return d == c10::DeviceType::CUDA ? at::autocast::is_enabled() : at::autocast::is_cpu_enabled();
#endif
}

void SetEnabled(c10::DeviceType d, bool on) {
#ifdef D3FLOW_AUTOCAST_DEVICE_GENERIC
  at::autocast::set_autocast_enabled(d, on);
#else
  if (d == c10::DeviceType::CUDA) {
    at::autocast::set_enabled(on);
  } else {
    at::autocast::set_cpu_enabled(on);
  }
#endif
}

c10::ScalarType GetDtype(c10::DeviceType d) {
#ifdef D3FLOW_AUTOCAST_DEVICE_GENERIC
  return at::autocast::get_autocast_dtype(d);
#else
  return d == c10::DeviceType::CUDA ? at::autocast::get_autocast_gpu_dtype() : at::autocast::get_autocast_cpu_dtype();
#endif
}

void SetDtype(c10::DeviceType d, c10::ScalarType t) {
#ifdef D3FLOW_AUTOCAST_DEVICE_GENERIC
  at::autocast::set_autocast_dtype(d, t);
#else
  if (d == c10::DeviceType::CUDA) {
    at::autocast::set_autocast_gpu_dtype(t);
  } else {
    at::autocast::set_autocast_cpu_dtype(t);
  }
#endif
}

}  // namespace

bool AutocastEnabled(c10::DeviceType device_type) { return IsEnabled(device_type); }

c10::ScalarType ResolveInferenceAmp(const std::string& amp, c10::DeviceType device_type, const std::string& field) {
  if (amp != "off" && amp != "fp16" && amp != "bf16") {
    throw InvalidArgument(field + " '" + amp + "': expected off | fp16 | bf16");
  }
  if (amp == "off") return c10::ScalarType::Undefined;
  if (device_type != c10::DeviceType::CUDA && device_type != c10::DeviceType::CPU) {
    throw InvalidArgument(field + " " + amp + ": autocast is supported on cuda and cpu only, not " +
                          c10::DeviceTypeName(device_type));
  }
  if (amp == "fp16") {
    if (device_type != c10::DeviceType::CUDA) {
      throw InvalidArgument(field + " fp16 needs a CUDA device (the CPU's autocast has no float16): use bf16 or "
                            "off on the CPU");
    }
    return c10::ScalarType::Half;
  }
  return c10::ScalarType::BFloat16;
}

std::string AmpDtypeName(c10::ScalarType dtype) {
  switch (dtype) {
    case c10::ScalarType::Undefined: return "off";
    case c10::ScalarType::Half: return "fp16";
    case c10::ScalarType::BFloat16: return "bf16";
    default: return "other";
  }
}

AutocastGuard::AutocastGuard(c10::DeviceType device_type, c10::ScalarType dtype) : device_type_(device_type) {
  if (dtype == c10::ScalarType::Undefined) return;
  prev_enabled_ = IsEnabled(device_type_);
  prev_dtype_ = GetDtype(device_type_);
  SetEnabled(device_type_, true);
  SetDtype(device_type_, dtype);
  at::autocast::increment_nesting();
  active_ = true;
}

AutocastGuard::~AutocastGuard() {
  if (!active_) return;
  // The outermost region drops the cached low-precision copies of the weights (training changes them at every
  // optimiser step).
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  SetEnabled(device_type_, prev_enabled_);
  SetDtype(device_type_, prev_dtype_);
}

struct AutocastOffGuard::Impl {
  c10::impl::ExcludeDispatchKeyGuard exclude{c10::autocast_dispatch_keyset};
};

AutocastOffGuard::AutocastOffGuard() : impl_(new Impl) {}
AutocastOffGuard::~AutocastOffGuard() { delete impl_; }

}  // namespace ops
}  // namespace d3flow
