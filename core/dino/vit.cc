// DINO ViT backbone: modules, position-embedding interpolation, official state-dict loading.
#include "core/dino/vit.h"

#include <torch/torch.h>
#include <torch/version.h>

#include <cmath>
#include <map>

#include "common/error.h"

namespace d3flow {
namespace dino {

VitConfig VitConfig::Small8() { return VitConfig(); }
VitConfig VitConfig::Small16() {
  VitConfig c;
  c.patch_size = 16;
  c.pretrain_grid = 14;
  return c;
}
VitConfig VitConfig::FromName(const std::string& name) {
  if (name == "vit_small8" || name == "vits8" || name == "vit_small") return Small8();
  if (name == "vit_small16" || name == "vits16") return Small16();
  throw InvalidArgument("DINO architecture '" + name + "': expected vit_small8 or vit_small16");
}
void VitConfig::Validate() const {
  const std::string o = "VitConfig";
  D3FLOW_CHECK_OPTION(patch_size >= 1 && patch_size <= 64, o, "patch_size", std::to_string(patch_size));
  D3FLOW_CHECK_OPTION(embed_dim >= 1, o, "embed_dim", std::to_string(embed_dim));
  D3FLOW_CHECK_OPTION(depth >= 1, o, "depth", std::to_string(depth));
  D3FLOW_CHECK_OPTION(num_heads >= 1 && embed_dim % num_heads == 0, o, "num_heads", std::to_string(num_heads));
  D3FLOW_CHECK_OPTION(mlp_hidden >= 1, o, "mlp_hidden", std::to_string(mlp_hidden));
  D3FLOW_CHECK_OPTION(pretrain_grid >= 1, o, "pretrain_grid", std::to_string(pretrain_grid));
}

namespace F = torch::nn::functional;

AttentionImpl::AttentionImpl(int64_t dim, int64_t heads) : heads_(heads) {
  qkv = register_module("qkv", torch::nn::Linear(torch::nn::LinearOptions(dim, 3 * dim).bias(true)));
  proj = register_module("proj", torch::nn::Linear(dim, dim));
}

at::Tensor AttentionImpl::forward(const at::Tensor& x, at::Tensor* keys, at::Tensor* attn_out) {
  const int64_t B = x.size(0), T = x.size(1), D = x.size(2), hd = D / heads_;
  const at::Tensor qkv_t = qkv(x).reshape({B, T, 3, heads_, hd}).permute({2, 0, 3, 1, 4});
  const at::Tensor q = qkv_t[0], k = qkv_t[1], v = qkv_t[2];  // [B,h,T,hd]
#if TORCH_VERSION_MAJOR >= 2
  // Blocks whose attention nobody reads use the fused kernel (flash / memory-efficient on CUDA); same scale.
  if (!keys && !attn_out)
    return proj(at::scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape({B, T, D}));
#endif
  const at::Tensor attn = torch::softmax(torch::matmul(q, k.transpose(-2, -1)) * (1.0 / std::sqrt(double(hd))), -1);
  if (keys) *keys = k;
  if (attn_out) *attn_out = attn;
  return proj(torch::matmul(attn, v).transpose(1, 2).reshape({B, T, D}));
}

MlpImpl::MlpImpl(int64_t dim, int64_t hidden) {
  fc1 = register_module("fc1", torch::nn::Linear(dim, hidden));
  fc2 = register_module("fc2", torch::nn::Linear(hidden, dim));
}
at::Tensor MlpImpl::forward(const at::Tensor& x) { return fc2(torch::gelu(fc1(x))); }

BlockImpl::BlockImpl(int64_t dim, int64_t heads, int64_t hidden) {
  const auto ln = torch::nn::LayerNormOptions({dim}).eps(1e-6);
  norm1 = register_module("norm1", torch::nn::LayerNorm(ln));
  attn = register_module("attn", Attention(dim, heads));
  norm2 = register_module("norm2", torch::nn::LayerNorm(ln));
  mlp = register_module("mlp", Mlp(dim, hidden));
}
at::Tensor BlockImpl::forward(const at::Tensor& x) {
  const at::Tensor y = x + attn(norm1(x));
  return y + mlp(norm2(y));
}

PatchEmbedImpl::PatchEmbedImpl(int64_t patch, int64_t dim) {
  proj = register_module("proj", torch::nn::Conv2d(torch::nn::Conv2dOptions(3, dim, patch).stride(patch)));
}

DinoVitImpl::DinoVitImpl(const VitConfig& c) : cfg_(c) {
  c.Validate();
  const int64_t D = c.embed_dim;
  cls_token = register_parameter("cls_token", torch::zeros({1, 1, D}));
  pos_embed = register_parameter("pos_embed", torch::zeros({1, 1 + int64_t(c.pretrain_grid) * c.pretrain_grid, D}));
  // DINO's init (trunc_normal std 0.02); weights are meant to come from a checkpoint.
  {
    torch::NoGradGuard g;
    cls_token.normal_(0, 0.02);
    pos_embed.normal_(0, 0.02);
  }
  patch_embed = register_module("patch_embed", PatchEmbed(c.patch_size, D));
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int i = 0; i < c.depth; ++i) blocks->push_back(Block(D, c.num_heads, c.mlp_hidden));
  norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({D}).eps(1e-6)));
}

at::Tensor DinoVitImpl::InterpolatePosEmbed(int gh, int gw, int image_h, int image_w, int stride) const {
  const int64_t N = pos_embed.size(1) - 1, D = pos_embed.size(2);
  const int64_t G = int64_t(std::llround(std::sqrt(double(N))));
  // DINO returns the table unchanged for the pretraining grid of a square image.
  if (int64_t(gh) * gw == N && image_h == image_w) return pos_embed;
  const at::Tensor cls = pos_embed.slice(1, 0, 1);
  const at::Tensor grid = pos_embed.slice(1, 1).reshape({1, G, G, D}).permute({0, 3, 1, 2});
  (void)stride;
  // scale factors (g + 0.1) / G as in DINO (its +0.1 avoids floor errors); the kernel maps coordinates with them.
  const at::Tensor out = at::upsample_bicubic2d(grid, {gh, gw}, /*align_corners=*/false, (gh + 0.1) / double(G),
                                                (gw + 0.1) / double(G));
  return torch::cat({cls, out.permute({0, 2, 3, 1}).reshape({1, int64_t(gh) * gw, D})}, 1);
}

VitFeatures DinoVitImpl::Extract(const at::Tensor& images, int stride, bool full) {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3, "DinoVit: images must be [B,3,H,W], got ", images.sizes());
  const int p = cfg_.patch_size;
  if (stride <= 0) stride = p;
  if (p % stride != 0)
    throw InvalidArgument(OptionError("DinoVit::Extract", "stride", std::to_string(stride), "patch_size % stride == 0"));
  const int H = int(images.size(2)), W = int(images.size(3));
  if (H < p || W < p)
    throw InvalidArgument("DinoVit: image " + std::to_string(W) + "x" + std::to_string(H) + " smaller than a patch");
  const int gh = 1 + (H - p) / stride, gw = 1 + (W - p) / stride;
  const int64_t B = images.size(0);
  at::Tensor x = F::conv2d(images, patch_embed->proj->weight,
                           F::Conv2dFuncOptions().bias(patch_embed->proj->bias).stride(stride));
  x = x.flatten(2).transpose(1, 2);  // [B,N,D]
  x = torch::cat({cls_token.expand({B, -1, -1}), x}, 1);
  x = x + InterpolatePosEmbed(gh, gw, H, W, stride);
  const int L = int(blocks->size());
  for (int i = 0; i + 1 < L; ++i) x = blocks->ptr<BlockImpl>(size_t(i))->forward(x);
  const auto last = blocks->ptr<BlockImpl>(size_t(L - 1));
  at::Tensor k, attn;
  const at::Tensor a = last->attn->forward(last->norm1(x), &k, &attn);
  VitFeatures f;
  f.grid_h = gh;
  f.grid_w = gw;
  const int64_t T = x.size(1), D = x.size(2);
  f.keys = k.permute({0, 2, 1, 3}).reshape({B, T, D}).slice(1, 1).contiguous();  // drop CLS
  f.cls_attn = attn.select(2, 0).slice(2, 1).contiguous();                        // [B,h,N]
  if (full) {
    x = x + a;
    x = x + last->mlp(last->norm2(x));
    f.tokens = norm(x);
  }
  return f;
}

std::vector<std::string> DinoVitImpl::LoadStateDict(const StateDict& sd) {
  std::map<std::string, at::Tensor> file;
  for (const auto& e : sd) file[e.first] = e.second;
  torch::NoGradGuard g;
  auto params = named_parameters(/*recurse=*/true);
  for (auto& p : params) {
    auto it = file.find(p.key());
    if (it == file.end()) throw InvalidArgument("DINO checkpoint: parameter '" + p.key() + "' missing");
    at::Tensor src = it->second.to(torch::kFloat);
    if (p.key() == "pos_embed" && src.dim() == 3 && src.size(2) == p.value().size(2) &&
        src.size(1) != p.value().size(1)) {
      const int64_t n = src.size(1) - 1, gs = int64_t(std::llround(std::sqrt(double(n))));
      if (gs * gs != n)
        throw InvalidArgument("DINO checkpoint: pos_embed has " + std::to_string(n) + " patch tokens, not a square grid");
      p.value().set_data(torch::empty_like(src));
      cfg_.pretrain_grid = int(gs);
    }
    if (src.sizes() != p.value().sizes()) {
      std::ostringstream m;
      m << "DINO checkpoint: parameter '" << p.key() << "' has shape " << src.sizes() << ", the model expects "
        << p.value().sizes();
      throw InvalidArgument(m.str());
    }
    p.value().copy_(src);
  }
  std::vector<std::string> unused;
  for (const auto& e : sd)
    if (!params.contains(e.first)) unused.push_back(e.first);
  return unused;
}

VitConfig ConfigFromStateDict(const StateDict& sd) {
  std::map<std::string, at::Tensor> m;
  int depth = 0;
  for (const auto& e : sd) {
    m[e.first] = e.second;
    if (e.first.compare(0, 7, "blocks.") == 0) depth = std::max(depth, 1 + std::atoi(e.first.c_str() + 7));
  }
  for (const char* k : {"patch_embed.proj.weight", "pos_embed", "blocks.0.mlp.fc1.weight"})
    if (!m.count(k)) throw InvalidArgument(std::string("DINO checkpoint: '") + k + "' missing (not a DINO ViT state dict?)");
  const at::Tensor w = m["patch_embed.proj.weight"];
  if (w.dim() != 4 || w.size(1) != 3 || w.size(2) != w.size(3))
    throw InvalidArgument("DINO checkpoint: patch_embed.proj.weight is not [D,3,p,p]");
  VitConfig c;
  c.patch_size = int(w.size(2));
  c.embed_dim = int(w.size(0));
  c.depth = depth;
  c.num_heads = std::max(1, c.embed_dim / 64);
  c.mlp_hidden = int(m["blocks.0.mlp.fc1.weight"].size(0));
  const int64_t n = m["pos_embed"].size(1) - 1;
  c.pretrain_grid = int(std::llround(std::sqrt(double(n))));
  c.Validate();
  return c;
}

DinoVit LoadDinoVit(const std::string& path, const std::string& checkpoint_key) {
  const StateDict sd = StripPrefixes(ReadTorchStateDict(path, checkpoint_key), {"module.", "backbone."});
  DinoVit model(ConfigFromStateDict(sd));
  try {
    model->LoadStateDict(sd);
  } catch (const InvalidArgument& e) {
    throw InvalidArgument(path + ": " + e.what());
  }
  model->eval();
  return model;
}

at::Tensor NormalizeImages(const at::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() == 4 && rgb.size(3) == 3, "NormalizeImages: rgb must be [B,H,W,3], got ", rgb.sizes());
  const auto o = torch::TensorOptions().dtype(torch::kFloat).device(rgb.device());
  const at::Tensor mean = torch::tensor({0.485f, 0.456f, 0.406f}, o).view({1, 3, 1, 1});
  const at::Tensor std = torch::tensor({0.229f, 0.224f, 0.225f}, o).view({1, 3, 1, 1});
  return (rgb.permute({0, 3, 1, 2}).to(torch::kFloat) / 255.0 - mean) / std;
}

}  // namespace dino
}  // namespace d3flow
