// core/ops/amp.h: the inference precision names (SlamOptions::amp, --amp of eval / bench-slam) and the autocast
// guards on the CPU (bf16; the same guards the trainer uses, trainer/amp_test).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>

#include "common/error.h"
#include "core/ops/amp.h"

namespace d3flow {
namespace ops {
namespace {

std::string ErrorOf(const std::string& amp, c10::DeviceType d) {
  try {
    ResolveInferenceAmp(amp, d, "--amp");
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

TEST(InferenceAmp, NamesAndErrors) {
  EXPECT_EQ(ResolveInferenceAmp("off", c10::DeviceType::CPU, "--amp"), c10::ScalarType::Undefined);
  EXPECT_EQ(ResolveInferenceAmp("off", c10::DeviceType::CUDA, "--amp"), c10::ScalarType::Undefined);
  EXPECT_EQ(ResolveInferenceAmp("bf16", c10::DeviceType::CPU, "--amp"), c10::ScalarType::BFloat16);
  EXPECT_EQ(ResolveInferenceAmp("bf16", c10::DeviceType::CUDA, "--amp"), c10::ScalarType::BFloat16);
  EXPECT_EQ(ResolveInferenceAmp("fp16", c10::DeviceType::CUDA, "--amp"), c10::ScalarType::Half);
  const std::string bad = ErrorOf("fp8", c10::DeviceType::CUDA);
  EXPECT_NE(bad.find("--amp 'fp8': expected off | fp16 | bf16"), std::string::npos) << bad;
  const std::string cpu16 = ErrorOf("fp16", c10::DeviceType::CPU);
  EXPECT_NE(cpu16.find("--amp fp16 needs a CUDA device"), std::string::npos) << cpu16;
  EXPECT_NE(cpu16.find("bf16 or off on the CPU"), std::string::npos) << cpu16;
  EXPECT_FALSE(ErrorOf("bf16", c10::DeviceType::Meta).empty());
  EXPECT_EQ(AmpDtypeName(c10::ScalarType::Undefined), "off");
  EXPECT_EQ(AmpDtypeName(c10::ScalarType::Half), "fp16");
  EXPECT_EQ(AmpDtypeName(c10::ScalarType::BFloat16), "bf16");
}

// The guard turns CPU autocast on for convolutions (what the SLAM's network is made of), nests, restores the
// previous state, and AutocastOffGuard keeps a region in fp32 inside it.
TEST(AutocastGuard, ConvolutionsRunInBf16InsideAndFp32After) {
  torch::NoGradGuard ng;
  torch::nn::Conv2d conv(torch::nn::Conv2dOptions(3, 4, 3).padding(1));
  const at::Tensor x = torch::randn({1, 3, 8, 8});
  EXPECT_EQ(conv->forward(x).scalar_type(), at::kFloat);
  {
    AutocastGuard g(c10::DeviceType::CPU, c10::ScalarType::BFloat16);
    EXPECT_EQ(conv->forward(x).scalar_type(), at::kBFloat16);
    {
      AutocastGuard inner(c10::DeviceType::CPU, c10::ScalarType::BFloat16);
      EXPECT_EQ(conv->forward(x).scalar_type(), at::kBFloat16);
    }
    EXPECT_EQ(conv->forward(x).scalar_type(), at::kBFloat16);  // the inner guard restored "on"
    {
      AutocastOffGuard off;
      EXPECT_EQ(conv->forward(x).scalar_type(), at::kFloat);
    }
    {
      AutocastGuard noop(c10::DeviceType::CPU, c10::ScalarType::Undefined);
      EXPECT_EQ(conv->forward(x).scalar_type(), at::kBFloat16);
    }
  }
  EXPECT_EQ(conv->forward(x).scalar_type(), at::kFloat);
}

}  // namespace
}  // namespace ops
}  // namespace d3flow
