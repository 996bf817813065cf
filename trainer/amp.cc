// The trainer's --amp policy (the autocast guards themselves: core/ops/amp.cc).
#include "trainer/amp.h"

#include "common/error.h"

namespace d3flow {
namespace train {

c10::ScalarType ResolveAmp(const std::string& amp, c10::DeviceType device_type) {
  if (device_type != c10::DeviceType::CUDA && device_type != c10::DeviceType::CPU) {
    throw InvalidArgument("--amp: autocast is supported on cuda and cpu only, not " +
                          c10::DeviceTypeName(device_type));
  }
  if (amp == "off") return c10::ScalarType::Undefined;
  if (amp == "bf16") return c10::ScalarType::BFloat16;
  // auto = fp32: on an H200, D3FlowNet at 224x160 / batch 1 / 10 iterations stepped in 0.700 s fp32 vs 0.773 s bf16
  // (bf16 saves memory: 4527 -> 3796 MiB peak). bf16 stays one flag away for memory-bound runs.
  if (amp == "auto") return c10::ScalarType::Undefined;
  throw InvalidArgument("--amp '" + amp + "': expected auto | bf16 | off (fp16 is not supported: it needs a "
                        "gradient scaler)");
}

std::string AmpName(c10::ScalarType dtype) {
  return dtype == c10::ScalarType::BFloat16 ? "bf16" : dtype == c10::ScalarType::Undefined ? "off" : "other";
}

}  // namespace train
}  // namespace d3flow
