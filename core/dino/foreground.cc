// DINO foreground prior: feature extraction, cluster selection by saliency votes, upsampling to the image.
#include "core/dino/foreground.h"

#include <torch/torch.h>

#include <cmath>

#include "common/error.h"

namespace d3flow {
namespace dino {

namespace F = torch::nn::functional;

void DinoMaskOptions::Validate() const {
  const std::string o = "DinoMaskOptions";
  D3FLOW_CHECK_OPTION(input_width >= 0 && input_height >= 0 && (input_width == 0) == (input_height == 0), o,
                      "input_width/input_height", std::to_string(input_width) + "x" + std::to_string(input_height));
  D3FLOW_CHECK_OPTION(stride >= 0, o, "stride", std::to_string(stride));
  D3FLOW_CHECK_OPTION(num_clusters >= 2 && num_clusters <= 256, o, "num_clusters", std::to_string(num_clusters));
  D3FLOW_CHECK_OPTION(kmeans_iters >= 1, o, "kmeans_iters", std::to_string(kmeans_iters));
  D3FLOW_CHECK_OPTION(saliency_threshold >= 0 && saliency_threshold <= 1, o, "saliency_threshold",
                      std::to_string(saliency_threshold));
  D3FLOW_CHECK_OPTION(vote_fraction > 0 && vote_fraction <= 1, o, "vote_fraction", std::to_string(vote_fraction));
  D3FLOW_CHECK_OPTION(max_foreground_fraction > 0 && max_foreground_fraction <= 1, o, "max_foreground_fraction",
                      std::to_string(max_foreground_fraction));
  D3FLOW_CHECK_OPTION(window_frames >= 1, o, "window_frames", std::to_string(window_frames));
  D3FLOW_CHECK_OPTION(max_fit_descriptors >= 100, o, "max_fit_descriptors", std::to_string(max_fit_descriptors));
  D3FLOW_CHECK_OPTION(batch_size >= 1, o, "batch_size", std::to_string(batch_size));
}

at::Tensor SelectForegroundClusters(const at::Tensor& labels, const at::Tensor& saliency, int64_t k,
                                    double thr, double votes, double max_fraction) {
  TORCH_CHECK(labels.dim() == 2 && saliency.sizes() == labels.sizes(), "SelectForegroundClusters: labels ",
              labels.sizes(), " and saliency ", saliency.sizes(), " must both be [F,N]");
  const at::Tensor onehot = torch::one_hot(labels, k).to(torch::kFloat);            // [F,N,K]
  const at::Tensor count = onehot.sum(1);                                            // [F,K]
  const at::Tensor sal = (onehot * saliency.to(torch::kFloat).unsqueeze(2)).sum(1);  // [F,K]
  const at::Tensor present = count > 0;
  const at::Tensor salient = present & (sal / count.clamp_min(1) > thr);
  const at::Tensor n_present = present.sum(0).to(torch::kFloat), n_salient = salient.sum(0).to(torch::kFloat);
  at::Tensor fg = (n_present > 0) & (n_salient >= torch::ceil(n_present * votes - 1e-9));
  if (max_fraction >= 1.0) return fg;
  // Cap the foreground share: drop chosen clusters from the least salient up.
  const at::Tensor size = count.sum(0).cpu(), mean_sal = (sal.sum(0) / count.sum(0).clamp_min(1)).cpu();
  at::Tensor chosen = fg.cpu().clone();
  const double total = double(labels.numel());
  const at::Tensor order = mean_sal.argsort().contiguous();  // ascending saliency
  double share = (size * chosen.to(torch::kFloat)).sum().item<double>() / total;
  for (int64_t i = 0; i < k && share > max_fraction; ++i) {
    const int64_t c = order[i].item<int64_t>();
    if (!chosen[c].item<bool>()) continue;
    chosen[c] = false;
    share -= size[c].item<double>() / total;
  }
  return chosen.to(fg.device());
}

at::Tensor PatchMaskToPrior(const at::Tensor& fg, int patch, int stride, int in_h, int in_w, int out_h, int out_w,
                            bool bilinear) {
  TORCH_CHECK(fg.dim() == 3, "PatchMaskToPrior: fg must be [B,gh,gw], got ", fg.sizes());
  const int64_t B = fg.size(0), gh = fg.size(1), gw = fg.size(2);
  const auto o = torch::TensorOptions().dtype(torch::kFloat).device(fg.device());
  // Output pixel centre -> ViT-input pixel -> patch-grid coordinate -> grid_sample's [-1, 1] (align_corners).
  auto axis = [&](int out, int in, int64_t g) {
    const at::Tensor px = (torch::arange(out, o) + 0.5) * (double(in) / out) - 0.5;
    const at::Tensor gc = (px - (patch / 2.0 - 0.5)) / stride;
    return g > 1 ? gc / double(g - 1) * 2 - 1 : torch::zeros_like(gc);
  };
  const at::Tensor gy = axis(out_h, in_h, gh), gx = axis(out_w, in_w, gw);
  const at::Tensor grid = torch::stack({gx.view({1, out_w}).expand({out_h, out_w}),
                                        gy.view({out_h, 1}).expand({out_h, out_w})}, -1)
                              .unsqueeze(0)
                              .expand({B, out_h, out_w, 2});
  F::GridSampleFuncOptions gs = F::GridSampleFuncOptions().padding_mode(torch::kBorder).align_corners(true);
  if (bilinear)
    gs.mode(torch::kBilinear);
  else
    gs.mode(torch::kNearest);
  const at::Tensor up = F::grid_sample(fg.to(torch::kFloat).unsqueeze(1), grid, gs).squeeze(1);
  return (up < 0.5).to(torch::kUInt8);  // foreground (>= 0.5) -> 0
}

DinoForeground::DinoForeground(DinoVit model, const DinoMaskOptions& options, c10::Device device)
    : model_(std::move(model)), opt_(options), device_(device) {
  opt_.Validate();
  model_->to(device_);
  model_->eval();
}

DinoForeground::Features DinoForeground::Extract(const at::Tensor& rgb) {
  TORCH_CHECK(rgb.dim() == 4 && rgb.size(3) == 3 && rgb.scalar_type() == torch::kUInt8,
              "DinoForeground::Extract: rgb must be uint8 [B,H,W,3], got ", rgb.sizes(), " ", rgb.scalar_type());
  torch::NoGradGuard ng;
  const int H = int(rgb.size(1)), W = int(rgb.size(2));
  const int in_h = opt_.input_height ? opt_.input_height : H, in_w = opt_.input_width ? opt_.input_width : W;
  std::vector<at::Tensor> keys, sal;
  Features f;
  for (int64_t b0 = 0; b0 < rgb.size(0); b0 += opt_.batch_size) {
    const int64_t b1 = std::min<int64_t>(rgb.size(0), b0 + opt_.batch_size);
    at::Tensor x = NormalizeImages(rgb.slice(0, b0, b1).to(device_));
    if (in_h != H || in_w != W) {
      const bool shrink = in_h <= H && in_w <= W;
      auto io = F::InterpolateFuncOptions().size(std::vector<int64_t>{in_h, in_w});
      if (shrink)
        io.mode(torch::kArea);
      else
        io.mode(torch::kBilinear).align_corners(false);
      x = F::interpolate(x, io);
    }
    const VitFeatures vf = model_->Extract(x, opt_.stride, false);
    keys.push_back(F::normalize(vf.keys, F::NormalizeFuncOptions().dim(-1)));
    at::Tensor s = vf.cls_attn.mean(1);  // [b,N]
    const at::Tensor lo = std::get<0>(s.min(1, true)), hi = std::get<0>(s.max(1, true));
    sal.push_back((s - lo) / (hi - lo).clamp_min(1e-12));
    f.grid_h = vf.grid_h;
    f.grid_w = vf.grid_w;
  }
  f.keys = torch::cat(keys, 0);
  f.saliency = torch::cat(sal, 0);
  f.in_h = in_h;
  f.in_w = in_w;
  return f;
}

at::Tensor DinoForeground::FitDescriptors(const at::Tensor& keys) const {
  const at::Tensor flat = keys.reshape({-1, keys.size(-1)});
  const int64_t n = flat.size(0), step = (n + opt_.max_fit_descriptors - 1) / opt_.max_fit_descriptors;
  return step > 1 ? flat.slice(0, 0, n, step) : flat;
}

at::Tensor DinoForeground::SegmentFrames(const at::Tensor& rgb, int out_h, int out_w) {
  torch::NoGradGuard ng;
  const Features f = Extract(rgb);
  KMeansOptions ko;
  ko.k = opt_.num_clusters;
  ko.max_iters = opt_.kmeans_iters;
  ko.seed = opt_.seed;
  const KMeansResult km = KMeans(FitDescriptors(f.keys), ko);
  const int64_t B = f.keys.size(0), N = f.keys.size(1);
  const at::Tensor labels = AssignClusters(f.keys.reshape({B * N, -1}), km.centroids).view({B, N});
  const at::Tensor fg = SelectForegroundClusters(labels, f.saliency, km.centroids.size(0), opt_.saliency_threshold,
                                                 opt_.vote_fraction, opt_.max_foreground_fraction);
  const at::Tensor patch_fg = fg.index({labels}).to(torch::kFloat).view({B, f.grid_h, f.grid_w});
  const int p = model_->config().patch_size, s = opt_.stride ? opt_.stride : p;
  return PatchMaskToPrior(patch_fg, p, s, f.in_h, f.in_w, out_h, out_w, opt_.bilinear).cpu();
}

at::Tensor DinoForeground::AddFrame(const at::Tensor& rgb, int out_h, int out_w) {
  TORCH_CHECK(rgb.dim() == 3, "DinoForeground::AddFrame: rgb must be [H,W,3], got ", rgb.sizes());
  torch::NoGradGuard ng;
  window_.push_back(Extract(rgb.unsqueeze(0)));
  if (window_.front().grid_h != window_.back().grid_h || window_.front().grid_w != window_.back().grid_w) {
    window_.erase(window_.begin(), window_.end() - 1);  // frame size changed: start over
    centroids_ = at::Tensor();
  }
  while (int(window_.size()) > opt_.window_frames) window_.pop_front();
  std::vector<at::Tensor> ks, ss;
  for (const auto& f : window_) {
    ks.push_back(f.keys);
    ss.push_back(f.saliency);
  }
  const at::Tensor keys = torch::cat(ks, 0), sal = torch::cat(ss, 0);  // [F,N,D], [F,N]
  KMeansOptions ko;
  ko.k = opt_.num_clusters;
  ko.max_iters = opt_.kmeans_iters;
  ko.seed = opt_.seed;
  const KMeansResult km = KMeans(FitDescriptors(keys), ko, centroids_);
  centroids_ = km.centroids;
  const int64_t Fn = keys.size(0), N = keys.size(1);
  const at::Tensor labels = AssignClusters(keys.reshape({Fn * N, -1}), km.centroids).view({Fn, N});
  const at::Tensor fg = SelectForegroundClusters(labels, sal, km.centroids.size(0), opt_.saliency_threshold,
                                                 opt_.vote_fraction, opt_.max_foreground_fraction);
  const Features& cur = window_.back();
  const at::Tensor patch_fg = fg.index({labels[Fn - 1]}).to(torch::kFloat).view({1, cur.grid_h, cur.grid_w});
  const int p = model_->config().patch_size, s = opt_.stride ? opt_.stride : p;
  return PatchMaskToPrior(patch_fg, p, s, cur.in_h, cur.in_w, out_h, out_w, opt_.bilinear).squeeze(0).cpu();
}

void DinoForeground::Reset() {
  window_.clear();
  centroids_ = at::Tensor();
}

c10::Device ParseDevice(const std::string& s) {
  if (s == "auto") return torch::cuda::is_available() ? c10::Device(c10::kCUDA, 0) : c10::Device(c10::kCPU);
  try {
    const c10::Device d(s);
    if (d.is_cuda() && !torch::cuda::is_available())
      throw InvalidArgument("device '" + s + "': CUDA is not available in this build or on this machine");
    if (!d.is_cuda() && !d.is_cpu()) throw InvalidArgument("device '" + s + "': expected auto, cpu or cuda[:N]");
    return d;
  } catch (const c10::Error&) {
    throw InvalidArgument("device '" + s + "': expected auto, cpu or cuda[:N]");
  }
}

}  // namespace dino
}  // namespace d3flow
