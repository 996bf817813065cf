// Photometric building blocks of the self-supervised losses: 3x3 SSIM, the SSIM+L1 error pe(), and bilinear
// sampling of images at pixel coordinates with an in-bounds mask.
#pragma once

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace losses {

// SSIM (Wang et al. 2004) over 3x3 windows with uniform weights and reflection padding (monodepth2's variant,
// which the paper's pe() follows): for every pixel, with window means mu, variances sigma^2 = E[x^2] - mu^2 and
// covariance sigma_ab = E[ab] - mu_a mu_b,
//   SSIM = (2 mu_a mu_b + c1)(2 sigma_ab + c2) / ((mu_a^2 + mu_b^2 + c1)(sigma_a^2 + sigma_b^2 + c2)).
// a, b: [B, C, H, W] float (intensities in [0, 1] for the default c1 = 0.01^2, c2 = 0.03^2), H, W >= 2.
// Returns the SSIM map [B, C, H, W] in [-1, 1].
at::Tensor Ssim3x3(const at::Tensor& a, const at::Tensor& b, double c1 = 1e-4, double c2 = 9e-4);

// pe(a, b) = alpha / 2 (1 - SSIM(a, b)) + (1 - alpha) |a - b|, averaged over channels (paper §3.4).
// a, b: [B, C, H, W] in [0, 1]. alpha = 0 gives the plain L1 error. Returns [B, 1, H, W].
at::Tensor PhotometricError(const at::Tensor& a, const at::Tensor& b, double alpha);

// Bilinear sampling of images [B, C, H, W] at pixel coordinates coords [B, H', W', 2] = (u, v) (column, row;
// pixel centres at integers, as core/geometry). Outside the image the result is 0 (zero padding). Returns the
// samples [B, C, H', W'] and, in *inside (if given), [B, 1, H', W'] float 1 where 0 <= u <= W-1, 0 <= v <= H-1.
// Differentiable in images and coords.
at::Tensor SampleBilinear(const at::Tensor& images, const at::Tensor& coords, at::Tensor* inside = nullptr);

}  // namespace losses
}  // namespace d3flow
