// Helpers of the core/dino tests: scratch files and a DINO state dict in the official key layout.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

#include <torch/torch.h>

#include "core/dino/state_dict.h"

namespace d3flow {
namespace dino {
namespace testing {

inline std::string ScratchFile(const std::string& tag) {
  return (std::filesystem::temp_directory_path() / ("d3flow_dino_" + tag + "_" + std::to_string(::getpid()) + ".pth"))
      .string();
}

// The keys and shapes of dino_deitsmall{8,16}_pretrain.pth, written out by hand from DINO's vision_transformer.py
// (not from our module) so a naming slip in the module fails the test. Random values, std 0.02 (LayerNorm
// weights around 1) so activations stay in range. depth < 12 makes small files for error tests.
inline StateDict OfficialLayout(int patch, uint64_t seed = 0, int depth = 12) {
  torch::manual_seed(seed);
  const int64_t D = 384, G = 224 / patch;
  StateDict sd;
  auto add = [&](const std::string& k, std::vector<int64_t> shape, bool ln_weight = false) {
    at::Tensor t = torch::randn(shape) * 0.02;
    if (ln_weight) t = t + 1.0;
    sd.emplace_back(k, t);
  };
  add("cls_token", {1, 1, D});
  add("pos_embed", {1, 1 + G * G, D});
  add("patch_embed.proj.weight", {D, 3, patch, patch});
  add("patch_embed.proj.bias", {D});
  for (int i = 0; i < depth; ++i) {
    const std::string b = "blocks." + std::to_string(i) + ".";
    add(b + "norm1.weight", {D}, true);
    add(b + "norm1.bias", {D});
    add(b + "attn.qkv.weight", {3 * D, D});
    add(b + "attn.qkv.bias", {3 * D});
    add(b + "attn.proj.weight", {D, D});
    add(b + "attn.proj.bias", {D});
    add(b + "norm2.weight", {D}, true);
    add(b + "norm2.bias", {D});
    add(b + "mlp.fc1.weight", {4 * D, D});
    add(b + "mlp.fc1.bias", {4 * D});
    add(b + "mlp.fc2.weight", {D, 4 * D});
    add(b + "mlp.fc2.bias", {D});
  }
  add("norm.weight", {D}, true);
  add("norm.bias", {D});
  return sd;
}

}  // namespace testing
}  // namespace dino
}  // namespace d3flow
