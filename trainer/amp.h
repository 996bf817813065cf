// Mixed precision for training: the --amp option (TrainOptions::amp). The autocast guards live in core/ops/amp.h
// (shared with the SLAM's inference precision; the only place that touches ATen's autocast API and its
// LibTorch 1.13 / 2.x difference) and are used here under their trainer names.
//
// bf16 needs no gradient scaler (its exponent range is fp32's), so there is no GradScaler here; fp16 is
// deliberately not offered for training.
#pragma once

#include <string>

#include <c10/core/DeviceType.h>
#include <c10/core/ScalarType.h>

#include "core/ops/amp.h"

namespace d3flow {
namespace train {

using ops::AutocastGuard;
using ops::AutocastOffGuard;

// "--amp": off | bf16 | auto (= off: bf16 was measured slower on an H200 at our training size, see amp.cc). Returns the autocast dtype for `device_type`
// (kBFloat16), or ScalarType::Undefined when off. bf16 on the CPU is allowed (CPU autocast; slow, for tests).
// Throws InvalidArgument on any other value or device type.
c10::ScalarType ResolveAmp(const std::string& amp, c10::DeviceType device_type);

// The name of an amp dtype for logs and metrics: "bf16" or "off".
std::string AmpName(c10::ScalarType dtype);

}  // namespace train
}  // namespace d3flow
