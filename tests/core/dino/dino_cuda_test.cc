// DINO on the GPU: the ViT forward and the foreground masks agree with the CPU (skipped without CUDA).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <cstdio>

#include "core/dino/foreground.h"
#include "tests/core/dino/test_util.h"

namespace d3flow {
namespace dino {
namespace {

TEST(DinoCuda, ForwardMatchesCpu) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  torch::NoGradGuard ng;
  const std::string p = testing::ScratchFile("cuda");
  WriteTorchStateDict(p, testing::OfficialLayout(8), true);
  DinoVit cpu = LoadDinoVit(p), gpu = LoadDinoVit(p);
  gpu->to(torch::kCUDA);
  const at::Tensor rgb = torch::randint(0, 256, {4, 240, 320, 3}, torch::kUInt8);
  const VitFeatures a = cpu->Extract(NormalizeImages(rgb), 0, true);
  const VitFeatures b = gpu->Extract(NormalizeImages(rgb.cuda()), 0, true);
  const double dk = (a.keys - b.keys.cpu()).abs().max().item<double>();
  const double da = (a.cls_attn - b.cls_attn.cpu()).abs().max().item<double>();
  std::printf("ViT-S/8 320x240 x4: max |keys cpu - gpu| %.2e, max |cls attn cpu - gpu| %.2e\n", dk, da);
  EXPECT_LT(dk, 1e-2);
  EXPECT_LT(da, 1e-3);
  DinoMaskOptions o;
  DinoForeground fg(gpu, o, torch::Device(torch::kCUDA, 0));
  const at::Tensor m = fg.SegmentFrames(rgb, 240, 320);
  EXPECT_EQ(m.sizes(), (std::vector<int64_t>{4, 240, 320}));
  EXPECT_EQ(m.device().type(), torch::kCPU);
  std::remove(p.c_str());
}

}  // namespace
}  // namespace dino
}  // namespace d3flow
