// Self-supervised losses of D3FlowSLAM: geometry/flow photometric, prior-mask and artificial-mask BCE.
#include "core/losses/losses.h"

#include <cmath>

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/projective.h"
#include "core/losses/photometric.h"

namespace d3flow {
namespace losses {

namespace F = torch::nn::functional;

Variant ParseVariant(const std::string& s) {
  if (s == "sf") return Variant::kStaticFlow;
  if (s == "df") return Variant::kDualFlow;
  if (s == "full" || s == "df+prior") return Variant::kDualFlowPrior;
  throw InvalidArgument("loss variant '" + s + "': expected sf | df | full");
}

std::string VariantName(Variant v) {
  switch (v) {
    case Variant::kStaticFlow: return "sf";
    case Variant::kDualFlow: return "df";
    case Variant::kDualFlowPrior: return "full";
  }
  return "?";
}

void LossOptions::Validate() const {
  const char* o = "LossOptions";
  D3FLOW_CHECK_OPTION(w_geo >= 0, o, "w_geo", std::to_string(w_geo));
  D3FLOW_CHECK_OPTION(w_flow >= 0, o, "w_flow", std::to_string(w_flow));
  D3FLOW_CHECK_OPTION(w_prior >= 0, o, "w_prior", std::to_string(w_prior));
  D3FLOW_CHECK_OPTION(w_art >= 0, o, "w_art", std::to_string(w_art));
  D3FLOW_CHECK_OPTION(w_dyn >= 0, o, "w_dyn", std::to_string(w_dyn));
  D3FLOW_CHECK_OPTION(w_target >= 0, o, "w_target", std::to_string(w_target));
  D3FLOW_CHECK_OPTION(gamma > 0 && gamma <= 1, o, "gamma", std::to_string(gamma));
  D3FLOW_CHECK_OPTION(ssim_alpha >= 0 && ssim_alpha <= 1, o, "ssim_alpha", std::to_string(ssim_alpha));
  D3FLOW_CHECK_OPTION(art_threshold_px > 0, o, "art_threshold_px", std::to_string(art_threshold_px));
  D3FLOW_CHECK_OPTION(art_median_factor >= 0, o, "art_median_factor", std::to_string(art_median_factor));
}

LossOptions::ArtSource ParseArtSource(const std::string& s) {
  if (s == "flow") return LossOptions::ArtSource::kDynamicFlow;
  if (s == "target") return LossOptions::ArtSource::kTarget;
  throw InvalidArgument("--art-source: '" + s + "' is not one of flow | target");
}

at::Tensor ResidualArtificialMask(const at::Tensor& residual, double threshold_px, double median_factor) {
  TORCH_CHECK(residual.dim() == 5 && residual.size(-1) == 2,
              "ResidualArtificialMask: residual must be [B, E, H, W, 2], got ", residual.sizes());
  torch::NoGradGuard no_grad;
  const at::Tensor r = residual.detach().norm(2, -1);  // [B,E,H,W]
  at::Tensor thr = torch::full({}, threshold_px, r.options());
  if (median_factor > 0) {
    const at::Tensor med = std::get<0>(r.flatten(2).median(-1)).unsqueeze(-1).unsqueeze(-1);  // [B,E,1,1]
    thr = torch::maximum(thr, med * median_factor);
  }
  return (r <= thr).to(r.scalar_type());
}

namespace {

void CheckClip(const ClipInputs& c) {
  TORCH_CHECK(c.images.dim() == 5 && c.images.size(2) == 3, "ClipInputs.images must be [B, N, 3, H, W], got ",
              c.images.sizes());
  TORCH_CHECK(c.prior_mask.dim() == 4 && c.prior_mask.size(0) == c.images.size(0) &&
                  c.prior_mask.size(1) == c.images.size(1) && c.prior_mask.size(2) == c.images.size(3) &&
                  c.prior_mask.size(3) == c.images.size(4),
              "ClipInputs.prior_mask must be [B, N, H, W] matching images, got ", c.prior_mask.sizes());
  TORCH_CHECK(c.ii.dim() == 1 && c.ii.sizes() == c.jj.sizes(), "ClipInputs.ii/jj must be [E]");
}

// Frames of edge sources (or targets) as [B*E, C, H, W].
at::Tensor EdgeFrames(const at::Tensor& per_frame, const at::Tensor& idx) {
  at::Tensor x = per_frame.index_select(1, idx.to(per_frame.device()));
  auto s = x.sizes().vec();
  std::vector<int64_t> out{s[0] * s[1]};
  out.insert(out.end(), s.begin() + 2, s.end());
  return x.reshape(out);
}

at::Tensor PerClipMean(const at::Tensor& value, const at::Tensor& mask, int64_t B) {
  return (value * mask).reshape({B, -1}).sum(1) / mask.reshape({B, -1}).sum(1).clamp_min(1.0);
}

}  // namespace

at::Tensor GeometricPhotometricLoss(const ClipInputs& clip, const at::Tensor& poses, const at::Tensor& disps,
                                    double alpha, bool use_prior) {
  CheckClip(clip);
  const int64_t B = clip.images.size(0), H = clip.images.size(3), W = clip.images.size(4), E = clip.ii.numel();
  TORCH_CHECK(disps.dim() == 4 && disps.size(2) == H && disps.size(3) == W,
              "GeometricPhotometricLoss: disps must be [B, N, H, W] at the images' resolution, got ", disps.sizes());
  geo::ProjectiveResult r = geo::ProjectiveTransform(poses, disps, clip.intrinsics, clip.ii, clip.jj);
  const at::Tensor imgs = clip.images / 255.0;
  const at::Tensor Ii = EdgeFrames(imgs, clip.ii), Ij = EdgeFrames(imgs, clip.jj);
  at::Tensor inside;
  const at::Tensor warped = SampleBilinear(Ij, r.coords.reshape({B * E, H, W, 2}), &inside);
  const at::Tensor pe = PhotometricError(Ii, warped, alpha);  // [B*E, 1, H, W]
  at::Tensor mask = inside * r.valid.reshape({B * E, 1, H, W}).detach();
  if (use_prior) mask = mask * EdgeFrames(clip.prior_mask, clip.ii).unsqueeze(1);
  return PerClipMean(pe, mask.detach(), B);
}

at::Tensor UpsampleFlow8(const at::Tensor& flow8, int64_t H, int64_t W) {
  TORCH_CHECK(flow8.dim() == 5 && flow8.size(-1) == 2 && flow8.size(2) * 8 == H && flow8.size(3) * 8 == W,
              "UpsampleFlow8: flow must be [B, E, H/8, W/8, 2] for images of ", H, "x", W, ", got ", flow8.sizes());
  const int64_t B = flow8.size(0), E = flow8.size(1), h = flow8.size(2), w = flow8.size(3);
  const at::Tensor x = flow8.reshape({B * E, h, w, 2}).permute({0, 3, 1, 2});
  const at::Tensor up = F::interpolate(
      x, F::InterpolateFuncOptions().size(std::vector<int64_t>{H, W}).mode(torch::kBilinear).align_corners(false));
  return (8.0 * up).permute({0, 2, 3, 1}).reshape({B, E, H, W, 2});
}

at::Tensor FlowPhotometricLoss(const ClipInputs& clip, const at::Tensor& flow) {
  CheckClip(clip);
  const int64_t B = clip.images.size(0), H = clip.images.size(3), W = clip.images.size(4), E = clip.ii.numel();
  TORCH_CHECK(flow.dim() == 5 && flow.size(1) == E && flow.size(2) == H && flow.size(3) == W && flow.size(4) == 2,
              "FlowPhotometricLoss: flow must be [B, E, H, W, 2] at the images' resolution, got ", flow.sizes());
  const at::Tensor grid = geo::CoordsGrid(H, W, flow.options());
  const at::Tensor imgs = clip.images / 255.0;
  const at::Tensor Ii = EdgeFrames(imgs, clip.ii), Ij = EdgeFrames(imgs, clip.jj);
  at::Tensor inside;
  const at::Tensor warped = SampleBilinear(Ij, (grid + flow).reshape({B * E, H, W, 2}), &inside);
  return PerClipMean(PhotometricError(Ii, warped, 0.0), inside.detach(), B);
}

at::Tensor MaskBce(const at::Tensor& mask_logits, const at::Tensor& target) {
  TORCH_CHECK(mask_logits.dim() == target.dim() + 1 &&
                  mask_logits.sizes().slice(0, target.dim()) == target.sizes(),
              "MaskBce: mask_logits [..., C] must extend target [...], got ", mask_logits.sizes(), " and ",
              target.sizes());
  const at::Tensor t = target.detach().to(mask_logits.dtype()).unsqueeze(-1).expand_as(mask_logits);
  const at::Tensor bce = F::binary_cross_entropy_with_logits(
      mask_logits, t, F::BinaryCrossEntropyWithLogitsFuncOptions().reduction(torch::kNone));
  return bce.reshape({mask_logits.size(0), -1}).mean(1);
}

at::Tensor ArtificialMask(const at::Tensor& p_cam, const at::Tensor& p_flow, double threshold_px) {
  torch::NoGradGuard no_grad;
  TORCH_CHECK(p_cam.sizes() == p_flow.sizes() && p_cam.size(-1) == 2,
              "ArtificialMask: p_cam and p_flow must be [..., 2] of one shape");
  return ((p_cam - p_flow).norm(2, -1) <= threshold_px).to(p_cam.dtype());
}

LossResult SelfSupervisedLoss(const ClipInputs& clip, const std::vector<Estimate>& estimates,
                              const LossOptions& options) {
  options.Validate();
  if (estimates.empty()) throw InvalidArgument("SelfSupervisedLoss: no iterations (estimates is empty)");
  CheckClip(clip);
  const int64_t K = int64_t(estimates.size());
  const int64_t H = clip.images.size(3), W = clip.images.size(4);
  const bool dual = options.variant != Variant::kStaticFlow;
  const bool prior = options.variant == Variant::kDualFlowPrior;
  const at::Tensor grid = geo::CoordsGrid(H, W, clip.images.options());
  const at::Tensor prior_ii = clip.prior_mask.index_select(1, clip.ii.to(clip.prior_mask.device()));  // [B,E,H,W]

  at::Tensor geo_sum = torch::zeros({}, clip.images.options()), flow_sum = geo_sum.clone();
  at::Tensor prior_sum = geo_sum.clone(), art_sum = geo_sum.clone(), dyn_sum = geo_sum.clone();
  at::Tensor target_sum = geo_sum.clone();
  bool have_target = false;
  for (int64_t k = 0; k < K; ++k) {
    const Estimate& e = estimates[size_t(k)];
    const double w = std::pow(options.gamma, double(K - 1 - k));
    geo_sum = geo_sum + w * GeometricPhotometricLoss(clip, e.poses, e.disps, options.ssim_alpha, prior).mean();
    if (options.w_target > 0 && e.target_flow8.defined()) {
      target_sum = target_sum + w * FlowPhotometricLoss(clip, UpsampleFlow8(e.target_flow8, H, W)).mean();
      have_target = true;
    }
    if (!dual) {
      // SF: the only flow is the static flow induced by (poses, disps).
      at::Tensor fs = std::get<0>(geo::InducedFlow(e.poses, e.disps, clip.intrinsics, clip.ii, clip.jj));
      flow_sum = flow_sum + w * FlowPhotometricLoss(clip, fs).mean();
      continue;
    }
    TORCH_CHECK(e.optical_flow.defined() && e.mask_logits.defined(),
                "SelfSupervisedLoss: dual-flow variants need optical_flow and mask_logits at iteration ", k);
    flow_sum = flow_sum + w * FlowPhotometricLoss(clip, e.optical_flow).mean();
    if (prior) prior_sum = prior_sum + w * MaskBce(e.mask_logits, prior_ii).mean();
    at::Tensor m_art, fd;
    const bool art_from_target = options.art_source == LossOptions::ArtSource::kTarget &&
                                 e.target_flow8.defined() && e.static_flow8.defined();
    if (art_from_target) {
      torch::NoGradGuard no_grad;
      const at::Tensor residual =
          UpsampleFlow8(e.target_flow8.detach(), H, W) - UpsampleFlow8(e.static_flow8.detach(), H, W);
      m_art = ResidualArtificialMask(residual, options.art_threshold_px, options.art_median_factor);
      if (e.dynamic_flow.defined()) fd = e.dynamic_flow;
      else fd = std::get<0>(geo::InducedFlow(e.poses.detach(), e.disps.detach(), clip.intrinsics, clip.ii, clip.jj));
    } else if (e.dynamic_flow.defined()) {
      fd = e.dynamic_flow;
      m_art = ResidualArtificialMask(fd, options.art_threshold_px, options.art_median_factor);
    } else {
      torch::NoGradGuard no_grad;
      at::Tensor fs =
          std::get<0>(geo::InducedFlow(e.poses.detach(), e.disps.detach(), clip.intrinsics, clip.ii, clip.jj));
      m_art = ArtificialMask(grid + fs, grid + e.optical_flow.detach(), options.art_threshold_px);
      fd = fs;  // placeholder, replaced below (F_o - F_s with F_s held fixed)
    }
    art_sum = art_sum + w * MaskBce(e.mask_logits, m_art).mean();
    if (options.w_dyn > 0) {
      // The gradient reaches the dynamic flow only (F_s held fixed when F_d is not given).
      if (!e.dynamic_flow.defined()) fd = e.optical_flow - fd;
      const int64_t B = clip.images.size(0);
      dyn_sum = dyn_sum + w * fd.abs().sum(-1).reshape({B, -1}).mean(1).mean();
    }
  }
  LossResult r;
  r.terms["geo"] = geo_sum;
  r.terms["flow"] = flow_sum;
  r.terms["prior_mask"] = prior_sum;
  r.terms["art_mask"] = art_sum;
  if (dual && options.w_dyn > 0) r.terms["dyn_l1"] = dyn_sum;
  if (have_target) r.terms["target"] = target_sum;
  r.total = options.w_geo * geo_sum + options.w_flow * flow_sum;
  if (prior) r.total = r.total + options.w_prior * prior_sum;
  if (dual) r.total = r.total + options.w_art * art_sum;
  if (dual && options.w_dyn > 0) r.total = r.total + options.w_dyn * dyn_sum;
  if (have_target) r.total = r.total + options.w_target * target_sum;
  return r;
}

}  // namespace losses
}  // namespace d3flow
