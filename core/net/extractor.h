// DROID's BasicEncoder: conv7x7/2 (3->32), residual stages 32, 64 (/2), 128 (/2), conv1x1 out; stride 8.
// Used as fnet (128 channels, instance norm) and cnet (256 channels, no norm). Parameter names follow DROID's
// state dict: conv1.*, layer{1,2,3}.{0,1}.conv{1,2}.*, layer{2,3}.0.downsample.0.*, conv2.*. Instance norm has
// no affine parameters (nn.InstanceNorm2d defaults), so it adds no state-dict entries.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

namespace d3flow {
namespace net {

class ResidualBlockImpl : public torch::nn::Module {
 public:
  ResidualBlockImpl(int64_t in_planes, int64_t planes, bool instance_norm, int64_t stride);
  // x: [B, in_planes, H, W] -> [B, planes, H/stride, W/stride].
  at::Tensor forward(const at::Tensor& x);

 private:
  bool norm_;
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::Sequential downsample_{nullptr};  // 1x1 conv when stride > 1
};
TORCH_MODULE(ResidualBlock);

class BasicEncoderImpl : public torch::nn::Module {
 public:
  BasicEncoderImpl(int64_t output_dim, bool instance_norm);
  // x: [B, N, 3, H, W] normalised images (H, W multiples of 8) -> [B, N, output_dim, H/8, W/8].
  at::Tensor forward(const at::Tensor& x);

 private:
  bool norm_;
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::Sequential layer1_{nullptr}, layer2_{nullptr}, layer3_{nullptr};
};
TORCH_MODULE(BasicEncoder);

}  // namespace net
}  // namespace d3flow
