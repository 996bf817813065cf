// BasicEncoder and its residual blocks (DROID modules/extractor.py semantics).
#include "core/net/extractor.h"

#include <torch/torch.h>

namespace d3flow {
namespace net {
namespace {
at::Tensor MaybeNorm(const at::Tensor& x, bool norm) {
  // nn.InstanceNorm2d(planes): no affine, no running stats, eps 1e-5.
  return norm ? at::instance_norm(x, {}, {}, {}, {}, /*use_input_stats=*/true, 0.1, 1e-5, /*cudnn_enabled=*/true)
              : x;
}
torch::nn::Conv2d Conv(int64_t in, int64_t out, int64_t k, int64_t stride, int64_t pad) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).stride(stride).padding(pad));
}
}  // namespace

ResidualBlockImpl::ResidualBlockImpl(int64_t in_planes, int64_t planes, bool instance_norm, int64_t stride)
    : norm_(instance_norm) {
  conv1_ = register_module("conv1", Conv(in_planes, planes, 3, stride, 1));
  conv2_ = register_module("conv2", Conv(planes, planes, 3, 1, 1));
  if (stride != 1) downsample_ = register_module("downsample", torch::nn::Sequential(Conv(in_planes, planes, 1, stride, 0)));
}

at::Tensor ResidualBlockImpl::forward(const at::Tensor& x) {
  auto y = at::relu(MaybeNorm(conv1_->forward(x), norm_));
  y = at::relu(MaybeNorm(conv2_->forward(y), norm_));
  auto skip = downsample_ ? MaybeNorm(downsample_->forward(x), norm_) : x;
  return at::relu(skip + y);
}

BasicEncoderImpl::BasicEncoderImpl(int64_t output_dim, bool instance_norm) : norm_(instance_norm) {
  constexpr int64_t kDim = 32;
  conv1_ = register_module("conv1", Conv(3, kDim, 7, 2, 3));
  layer1_ = register_module("layer1", torch::nn::Sequential(ResidualBlock(kDim, kDim, norm_, 1),
                                                            ResidualBlock(kDim, kDim, norm_, 1)));
  layer2_ = register_module("layer2", torch::nn::Sequential(ResidualBlock(kDim, 2 * kDim, norm_, 2),
                                                            ResidualBlock(2 * kDim, 2 * kDim, norm_, 1)));
  layer3_ = register_module("layer3", torch::nn::Sequential(ResidualBlock(2 * kDim, 4 * kDim, norm_, 2),
                                                            ResidualBlock(4 * kDim, 4 * kDim, norm_, 1)));
  conv2_ = register_module("conv2", Conv(4 * kDim, output_dim, 1, 1, 0));
  // PyTorch's defaults in DROID: kaiming_normal_(fan_out, relu) for convs, zero bias.
  for (auto& p : named_parameters()) {
    if (p.key().find("weight") != std::string::npos && p.value().dim() == 4) {
      torch::NoGradGuard ng;
      torch::nn::init::kaiming_normal_(p.value(), 0.0, torch::kFanOut, torch::kReLU);
    } else if (p.key().find("bias") != std::string::npos) {
      torch::NoGradGuard ng;
      p.value().zero_();
    }
  }
}

at::Tensor BasicEncoderImpl::forward(const at::Tensor& x) {
  TORCH_CHECK(x.dim() == 5 && x.size(2) == 3, "BasicEncoder: x must be [B, N, 3, H, W], got ", x.sizes());
  const int64_t b = x.size(0), n = x.size(1);
  auto y = x.reshape({b * n, 3, x.size(3), x.size(4)});
  y = at::relu(MaybeNorm(conv1_->forward(y), norm_));
  y = layer3_->forward(layer2_->forward(layer1_->forward(y)));
  y = conv2_->forward(y);
  return y.reshape({b, n, y.size(1), y.size(2), y.size(3)});
}

}  // namespace net
}  // namespace d3flow
