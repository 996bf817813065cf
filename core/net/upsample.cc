// Convex upsampling (RAFT / DROID cvx_upsample) from torch ops.
#include "core/net/upsample.h"

#include <torch/torch.h>

namespace d3flow {
namespace net {

at::Tensor ConvexUpsample(const at::Tensor& data, const at::Tensor& mask, double scale) {
  TORCH_CHECK(data.dim() == 5, "ConvexUpsample: data must be [B, M, h, w, D], got ", data.sizes());
  const int64_t b = data.size(0), m = data.size(1), h = data.size(2), w = data.size(3), d = data.size(4);
  TORCH_CHECK(mask.dim() == 5 && mask.size(0) == b && mask.size(1) == m && mask.size(2) == 576 && mask.size(3) == h &&
                  mask.size(4) == w,
              "ConvexUpsample: mask must be [", b, ", ", m, ", 576, ", h, ", ", w, "], got ", mask.sizes());
  const int64_t n = b * m;
  auto x = data.reshape({n, h, w, d}).permute({0, 3, 1, 2});            // [n, D, h, w]
  auto wts = at::softmax(mask.reshape({n, 1, 9, 8, 8, h, w}), 2);
  auto nb = at::im2col(x * scale, {3, 3}, {1, 1}, {1, 1}, {1, 1});     // [n, D*9, h*w] (F.unfold)
  nb = nb.reshape({n, d, 9, 1, 1, h, w});
  auto up = (wts * nb).sum(2);                                          // [n, D, 8, 8, h, w]
  up = up.permute({0, 4, 2, 5, 3, 1}).reshape({b, m, 8 * h, 8 * w, d});
  return up;
}

}  // namespace net
}  // namespace d3flow
