// 3x3 SSIM, the SSIM+L1 photometric error and bilinear sampling at pixel coordinates.
#include "core/losses/photometric.h"

#include <torch/torch.h>

namespace d3flow {
namespace losses {

namespace F = torch::nn::functional;

at::Tensor Ssim3x3(const at::Tensor& a, const at::Tensor& b, double c1, double c2) {
  TORCH_CHECK(a.dim() == 4 && a.sizes() == b.sizes(), "Ssim3x3: a, b must be [B, C, H, W] of one shape, got ",
              a.sizes(), " and ", b.sizes());
  TORCH_CHECK(a.size(2) >= 2 && a.size(3) >= 2, "Ssim3x3: H, W must be >= 2 for reflection padding");
  auto pad = [](const at::Tensor& x) { return F::pad(x, F::PadFuncOptions({1, 1, 1, 1}).mode(torch::kReflect)); };
  auto mean3 = [](const at::Tensor& x) { return F::avg_pool2d(x, F::AvgPool2dFuncOptions(3).stride(1)); };
  const at::Tensor ap = pad(a), bp = pad(b);
  const at::Tensor mu_a = mean3(ap), mu_b = mean3(bp);
  const at::Tensor var_a = mean3(ap * ap) - mu_a * mu_a;
  const at::Tensor var_b = mean3(bp * bp) - mu_b * mu_b;
  const at::Tensor cov = mean3(ap * bp) - mu_a * mu_b;
  const at::Tensor num = (2 * mu_a * mu_b + c1) * (2 * cov + c2);
  const at::Tensor den = (mu_a * mu_a + mu_b * mu_b + c1) * (var_a + var_b + c2);
  return num / den;
}

at::Tensor PhotometricError(const at::Tensor& a, const at::Tensor& b, double alpha) {
  at::Tensor l1 = (a - b).abs().mean(1, /*keepdim=*/true);
  if (alpha == 0.0) return l1;
  at::Tensor ssim = Ssim3x3(a, b).mean(1, /*keepdim=*/true);
  return alpha / 2.0 * (1.0 - ssim) + (1.0 - alpha) * l1;
}

at::Tensor SampleBilinear(const at::Tensor& images, const at::Tensor& coords, at::Tensor* inside) {
  TORCH_CHECK(images.dim() == 4, "SampleBilinear: images must be [B, C, H, W], got ", images.sizes());
  TORCH_CHECK(coords.dim() == 4 && coords.size(3) == 2 && coords.size(0) == images.size(0),
              "SampleBilinear: coords must be [B, H', W', 2] with images' batch, got ", coords.sizes());
  const int64_t H = images.size(2), W = images.size(3);
  const at::Tensor u = coords.select(3, 0), v = coords.select(3, 1);
  // align_corners=true: -1 and 1 are the centres of the first and last pixels.
  const at::Tensor grid = torch::stack({u * (2.0 / double(std::max<int64_t>(W - 1, 1))) - 1.0,
                                        v * (2.0 / double(std::max<int64_t>(H - 1, 1))) - 1.0}, -1);
  at::Tensor out = F::grid_sample(images, grid.to(images.dtype()),
                                  F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros)
                                      .align_corners(true));
  if (inside) {
    *inside = ((u >= 0) & (u <= double(W - 1)) & (v >= 0) & (v <= double(H - 1))).unsqueeze(1).to(images.dtype());
  }
  return out;
}

}  // namespace losses
}  // namespace d3flow
