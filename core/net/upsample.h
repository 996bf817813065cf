// RAFT's convex upsampling (DROID cvx_upsample): each full-resolution value is a softmax-weighted combination of
// the 3x3 coarse neighbourhood, with per-pixel weights predicted by GraphAgg.
#pragma once

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace net {

// data: [B, M, h, w, D]; mask: [B, M, 576, h, w] logits laid out (9 neighbours, 8 sub-rows, 8 sub-columns);
// scale multiplies the result (8 for flow in 1/8-resolution pixels, 1 for inverse depth and mask logits).
// Returns [B, M, 8h, 8w, D], same dtype/device.
at::Tensor ConvexUpsample(const at::Tensor& data, const at::Tensor& mask, double scale = 1.0);

}  // namespace net
}  // namespace d3flow
