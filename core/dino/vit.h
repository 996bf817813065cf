// DINO's ViT-S/8 and ViT-S/16 backbones (Caron et al. 2021, facebookresearch/dino vision_transformer.py) in
// LibTorch, with parameter names equal to the official checkpoints (dino_deitsmall8_pretrain.pth,
// dino_deitsmall16_pretrain.pth):
//   cls_token [1,1,384], pos_embed [1,1+G*G,384] (G = 28 for /8, 14 for /16: the 224x224 pretraining grid),
//   patch_embed.proj.{weight [384,3,p,p], bias}, blocks.{0..11}.{norm1, attn.qkv [1152,384], attn.proj,
//   norm2, mlp.fc1 [1536,384], mlp.fc2 [384,1536]}.{weight,bias}, norm.{weight,bias}.
// Pre-norm blocks x += attn(norm1(x)); x += mlp(norm2(x)), LayerNorm eps 1e-6, exact (erf) GELU, qkv with bias,
// attention scale head_dim^-1/2. Other image sizes interpolate the patch position embeddings bicubically the way
// DINO's interpolate_pos_encoding does (scale factors (g + 0.1) / G, so results match the Python model).
// A patch stride below the patch size (Amir et al.'s overlapping patches) changes only the conv stride and the
// grid: g = 1 + (H - p) / stride.
#pragma once

#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include "core/dino/state_dict.h"

namespace d3flow {
namespace dino {

struct VitConfig {
  int patch_size = 8;
  int embed_dim = 384;
  int depth = 12;
  int num_heads = 6;
  int mlp_hidden = 1536;
  int pretrain_grid = 28;  // pos_embed holds 1 + pretrain_grid^2 tokens
  static VitConfig Small8();   // ViT-S/8
  static VitConfig Small16();  // ViT-S/16
  // "vit_small8" | "vit_small16" (also "vits8", "vits16"); InvalidArgument otherwise.
  static VitConfig FromName(const std::string& name);
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int64_t dim, int64_t heads);
  // x: [B,T,D] -> out [B,T,D]; when keys/attn are given also k [B,heads,T,D/heads] and softmax attention
  // [B,heads,T,T] (rows = queries).
  at::Tensor forward(const at::Tensor& x, at::Tensor* keys = nullptr, at::Tensor* attn = nullptr);
  torch::nn::Linear qkv{nullptr}, proj{nullptr};

 private:
  int64_t heads_;
};
TORCH_MODULE(Attention);

class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int64_t dim, int64_t hidden);
  at::Tensor forward(const at::Tensor& x);  // [B,T,D] -> [B,T,D]
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(Mlp);

class BlockImpl : public torch::nn::Module {
 public:
  BlockImpl(int64_t dim, int64_t heads, int64_t hidden);
  at::Tensor forward(const at::Tensor& x);  // [B,T,D] -> [B,T,D]
  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  Attention attn{nullptr};
  Mlp mlp{nullptr};
};
TORCH_MODULE(Block);

class PatchEmbedImpl : public torch::nn::Module {
 public:
  PatchEmbedImpl(int64_t patch, int64_t dim);
  torch::nn::Conv2d proj{nullptr};
};
TORCH_MODULE(PatchEmbed);

// What the last block gives the foreground clustering.
struct VitFeatures {
  at::Tensor keys;      // [B,N,D] float32: last block's attention keys of the patch tokens (heads concatenated)
  at::Tensor cls_attn;  // [B,heads,N] float32: softmax attention of the CLS query over the patch tokens
  at::Tensor tokens;    // [B,1+N,D] after the final norm (only when requested, else undefined)
  int grid_h = 0, grid_w = 0;  // N = grid_h * grid_w, row-major
};

class DinoVitImpl : public torch::nn::Module {
 public:
  explicit DinoVitImpl(const VitConfig& config = VitConfig::Small8());
  const VitConfig& config() const { return cfg_; }

  // images: [B,3,H,W] float, normalised with ImageNet mean/std (NormalizeImages), H, W >= patch, any device.
  // stride: patch stride in pixels (0 = patch size); patch_size % stride == 0.
  // full=false stops after the last block's attention (all the clustering needs); full=true also returns tokens.
  VitFeatures Extract(const at::Tensor& images, int stride = 0, bool full = false);
  // The position embeddings for a grid_h x grid_w patch grid of an H x W image: [1,1+gh*gw,D].
  at::Tensor InterpolatePosEmbed(int grid_h, int grid_w, int image_h, int image_w, int stride) const;

  // Loads an official-layout state dict: every parameter must be present with its shape, except pos_embed whose
  // token count may differ (the parameter is resized to the file's grid, which must be square).
  // Returns the file's names that the model does not use (e.g. "head.weight"). Throws InvalidArgument naming the
  // missing parameter or the shape mismatch.
  std::vector<std::string> LoadStateDict(const StateDict& sd);

  at::Tensor cls_token, pos_embed;
  PatchEmbed patch_embed{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::LayerNorm norm{nullptr};

 private:
  VitConfig cfg_;
};
TORCH_MODULE(DinoVit);

// Infers the architecture from an official state dict (patch size from patch_embed.proj.weight, depth from the
// highest block index, heads = embed_dim / 64 as in DINO's ViT-S/B). InvalidArgument when keys are missing.
VitConfig ConfigFromStateDict(const StateDict& sd);

// Reads a checkpoint (ReadTorchStateDict, "module."/"backbone." stripped), builds the model it describes and
// loads it. Throws IoError / InvalidArgument from the reader and LoadStateDict.
DinoVit LoadDinoVit(const std::string& path, const std::string& checkpoint_key = "");

// rgb: [B,H,W,3] uint8 RGB (any device) -> [B,3,H,W] float32 on the same device, (x/255 - mean) / std with
// ImageNet's mean (0.485, 0.456, 0.406) and std (0.229, 0.224, 0.225), as DINO's transforms.
at::Tensor NormalizeImages(const at::Tensor& rgb);

}  // namespace dino
}  // namespace d3flow
