// DINO ViT: a checkpoint in the official key layout loads (ViT-S/8 and ViT-S/16 inferred from the file), the
// forward runs at sizes other than 224 (bicubic position embeddings), and the key/attention outputs are
// consistent with the plain block forward.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <cstdio>

#include "common/error.h"
#include "core/dino/vit.h"
#include "tests/core/dino/test_util.h"

namespace d3flow {
namespace dino {
namespace {

TEST(DinoVit, ModuleNamesAreTheOfficialOnes) {
  DinoVit m(VitConfig::Small8());
  const StateDict sd = testing::OfficialLayout(8);
  const auto params = m->named_parameters();
  EXPECT_EQ(params.size(), sd.size());
  for (const auto& e : sd) {
    ASSERT_TRUE(params.contains(e.first)) << e.first;
    EXPECT_EQ(params[e.first].sizes(), e.second.sizes()) << e.first;
  }
}

TEST(DinoVit, LoadsOfficialLayoutAndRunsOnCpu) {
  torch::NoGradGuard ng;
  for (int patch : {8, 16}) {
    const std::string p = testing::ScratchFile("vit" + std::to_string(patch));
    StateDict sd = testing::OfficialLayout(patch, uint64_t(patch));
    WriteTorchStateDict(p, sd, /*ordered_dict=*/true);
    DinoVit m = LoadDinoVit(p);
    EXPECT_EQ(m->config().patch_size, patch);
    EXPECT_EQ(m->config().pretrain_grid, 224 / patch);
    const auto params = m->named_parameters();
    for (const auto& e : sd) EXPECT_TRUE(torch::equal(params[e.first], e.second)) << e.first;
    // A non-square image of another size: 64x48 -> grid 8x6 (/8) or 4x3 (/16).
    torch::manual_seed(1);
    const at::Tensor rgb = torch::randint(0, 256, {2, 48, 64, 3}, torch::kUInt8);
    const auto t0 = std::chrono::steady_clock::now();
    const VitFeatures f = m->Extract(NormalizeImages(rgb), 0, /*full=*/true);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    const int gh = 48 / patch, gw = 64 / patch;
    EXPECT_EQ(f.grid_h, gh);
    EXPECT_EQ(f.grid_w, gw);
    EXPECT_EQ(f.keys.sizes(), (std::vector<int64_t>{2, gh * gw, 384}));
    EXPECT_EQ(f.cls_attn.sizes(), (std::vector<int64_t>{2, 6, gh * gw}));
    EXPECT_EQ(f.tokens.sizes(), (std::vector<int64_t>{2, 1 + gh * gw, 384}));
    EXPECT_TRUE(torch::isfinite(f.tokens).all().item<bool>());
    // CLS attention over patches = 1 - attention to itself: in (0, 1].
    const at::Tensor s = f.cls_attn.sum(-1);
    EXPECT_TRUE((s > 0).all().item<bool>() && (s <= 1 + 1e-5).all().item<bool>());
    // The manual last block (keys + attention) equals the module forward of every block.
    at::Tensor x = torch::nn::functional::conv2d(NormalizeImages(rgb), m->patch_embed->proj->weight,
                                                 torch::nn::functional::Conv2dFuncOptions()
                                                     .bias(m->patch_embed->proj->bias)
                                                     .stride(patch))
                       .flatten(2)
                       .transpose(1, 2);
    x = torch::cat({m->cls_token.expand({2, -1, -1}), x}, 1) + m->InterpolatePosEmbed(gh, gw, 48, 64, patch);
    for (size_t i = 0; i < m->blocks->size(); ++i) x = m->blocks->ptr<BlockImpl>(i)->forward(x);
    EXPECT_LT((m->norm(x) - f.tokens).abs().max().item<double>(), 1e-4);
    std::printf("ViT-S/%d CPU forward, 2 frames 64x48: %.1f ms\n", patch, ms);
    std::remove(p.c_str());
  }
}

TEST(DinoVit, PositionEmbeddingInterpolation) {
  torch::NoGradGuard ng;
  DinoVit m(VitConfig::Small8());
  // 224x224 (the pretraining grid) returns the table itself, as DINO does.
  EXPECT_TRUE(torch::equal(m->InterpolatePosEmbed(28, 28, 224, 224, 8), m->pos_embed));
  // A per-channel constant table stays constant under bicubic resampling (weights sum to 1).
  m->pos_embed.copy_(torch::arange(384, torch::kFloat).view({1, 1, 384}).expand({1, 785, 384}));
  const at::Tensor e = m->InterpolatePosEmbed(30, 40, 240, 320, 8);
  EXPECT_EQ(e.sizes(), (std::vector<int64_t>{1, 1 + 1200, 384}));
  EXPECT_LT((e - torch::arange(384, torch::kFloat).view({1, 1, 384})).abs().max().item<double>(), 1e-3);
}

TEST(DinoVit, OverlappingPatchStride) {
  torch::NoGradGuard ng;
  DinoVit m(VitConfig::Small8());
  const at::Tensor x = torch::randn({1, 3, 40, 48});
  const VitFeatures f = m->Extract(x, /*stride=*/4);
  EXPECT_EQ(f.grid_h, 1 + (40 - 8) / 4);
  EXPECT_EQ(f.grid_w, 1 + (48 - 8) / 4);
  EXPECT_THROW(m->Extract(x, 3), InvalidArgument);
}

TEST(DinoVit, BadCheckpointsAreNamed) {
  const std::string p = testing::ScratchFile("vitbad");
  // Two blocks keep the files small; the architecture (depth) is inferred from the file.
  StateDict sd = testing::OfficialLayout(8, 0, 2);
  sd.erase(sd.begin() + 5);  // blocks.0.norm1.bias goes missing
  WriteTorchStateDict(p, sd, true);
  try {
    LoadDinoVit(p);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("missing"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
  }
  sd = testing::OfficialLayout(8, 0, 2);
  sd[4].second = torch::zeros({7});  // blocks.0.norm1.weight: wrong shape
  WriteTorchStateDict(p, sd, true);
  EXPECT_THROW(LoadDinoVit(p), InvalidArgument);
  std::remove(p.c_str());
}

}  // namespace
}  // namespace dino
}  // namespace d3flow
