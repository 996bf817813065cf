// Self-supervised losses of D3FlowSLAM (paper §3.4; docs/architecture.md §5): geometry photometric, flow photometric,
// prior-mask BCE and artificial-mask BCE, summed over update iterations with weights gamma^(K-1-k).
// Nothing here reads ground truth: the inputs are images, prior masks, intrinsics, the frame graph and the
// network's estimates. (DROID's supervised losses live in core/losses/supervised.h, a baseline only.)
//
//   L = w_geo L_geo_ph + w_flow L_flow_ph + w_prior L_dino_mask + w_art L_art_mask        (100, 5, 0.05, 0.05)
//   L_geo_ph   = sum_p pe(I_i, I_j<Pi(G_ij Pi^-1(p, d_i))>) M_i / sum_p M_i,   pe = a/2 (1-SSIM) + (1-a) L1
//   L_flow_ph  = mean_p |I_i - I_j<p + F_o>|_1
//   L_dino     = BCE(M_d, M_prior_i),   L_art = BCE(M_d, M_art),   M_art = [|p_cam - p_flow|_2 <= mu]
// Optional (not in the paper, off by default): + w_dyn L_dyn, L_dyn = mean_p |F_o - F_s| (term "dyn_l1");
// + w_target L_target, L_target = mean_p |I_i - I_j<p + up8(T - p)>|_1 (term "target"): the flow photometric loss
// on the update's own target correspondences T (bilinearly upsampled from the 1/8 grid), so the matching gets a
// gradient that does not pass through the DBA.
// Every mean is taken per clip and then averaged over the batch, so the gradient of a batch of B clips is the
// mean of the per-clip gradients -- what the data-parallel trainer's averaged all-reduce needs to match one
// process with the combined batch. M_i (prior 1 = static background) is multiplied by the validity of the
// projection (both depths > kMinDepth) and by "lands inside I_j"; the flow loss counts in-bounds pixels only.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace losses {

// The paper's ablation (Tab. "vkitti ablation"):
//   kStaticFlow     SF: static flow only. F_o := F_s (the model's dynamic branch is off), no mask losses, geo loss
//                   over every pixel.
//   kDualFlow       DF: dual flow F_o = F_s + F_d, artificial-mask loss, no prior (geo loss over every pixel, no
//                   prior-mask BCE).
//   kDualFlowPrior  DF + prior (the full method): all four terms, geo loss weighted by the prior mask.
enum class Variant { kStaticFlow, kDualFlow, kDualFlowPrior };
Variant ParseVariant(const std::string& s);  // "sf" | "df" | "full"; InvalidArgument otherwise
std::string VariantName(Variant v);

struct LossOptions {
  Variant variant = Variant::kDualFlowPrior;
  double w_geo = 100.0;          // lambda_1, >= 0
  double w_flow = 5.0;           // lambda_2, >= 0
  double w_prior = 0.05;         // lambda_3, >= 0
  double w_art = 0.05;           // lambda_4, >= 0
  // Not in the paper: an L1 prior on the dynamic flow, w_dyn mean_p |F_o - F_s| (px, F_s held fixed), so that
  // "everything moves" (F_d explaining the whole flow, M_d = dynamic everywhere) is not free. 0 = off (paper).
  double w_dyn = 0.0;
  // Not in the paper: the flow photometric loss on the update's target flow (Estimate::target_flow8; estimates
  // without it contribute nothing). 0 = off (paper).
  double w_target = 0.0;
  double gamma = 0.9;            // iteration weight gamma^(K-1-k), in (0, 1]
  double ssim_alpha = 0.85;      // alpha of pe(), in [0, 1]
  double art_threshold_px = 0.5; // mu of M_art, pixels at the estimates' resolution, > 0
  // Not in the paper (session 22): where M_art's residual comes from. kDynamicFlow (default, the paper): |F_d|, the
  // network's dynamic flow. kTarget: |T - F_s| between the update's target correspondences and the static flow the
  // DBA's poses and depths induce (Estimate::target_flow8 / static_flow8, bilinearly upsampled; estimates without
  // them fall back to F_d) -- the motion-segmentation cue where the correspondences disagree with the rigid motion,
  // usable when --w-dyn keeps F_d at zero. art_median_factor > 0 (either source; F_d's too): the threshold is max(mu,
  // factor x the edge's median residual), so an edge whose fit is loose everywhere does not mark every pixel dynamic.
  enum class ArtSource { kDynamicFlow, kTarget };
  ArtSource art_source = ArtSource::kDynamicFlow;
  double art_median_factor = 0.0;  // >= 0; 0 = the absolute threshold mu alone
  // Throws d3flow::InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

// What the losses see of one batch of clips. All float tensors share dtype and device.
struct ClipInputs {
  at::Tensor images;      // [B, N, 3, H, W] RGB in [0, 255]
  at::Tensor prior_mask;  // [B, N, H, W] 1 = static background (prior), 0 = foreground / potentially dynamic
  at::Tensor intrinsics;  // [B, N, 4] fx fy cx cy in pixels of H x W
  at::Tensor ii, jj;      // [E] int64 edges (source i, target j)
};

// One update iteration's estimates at the images' resolution H x W.
struct Estimate {
  at::Tensor poses;         // [B, N, 7] SE3 T_cw
  at::Tensor disps;         // [B, N, H, W] inverse depth
  at::Tensor optical_flow;  // [B, E, H, W, 2] F_o in pixels (ignored / may be undefined for kStaticFlow)
  at::Tensor mask_logits;   // [B, E, H, W, C] (C = 1 or 2), M_d = sigmoid (ignored / may be undefined for SF)
  // [B, E, H, W, 2] F_d in pixels, optional. When given, M_art = [|F_d| <= mu] and L_dyn use it: p_cam - p_flow
  // = F_s - F_o = -F_d in the network's own representation. Without it F_s is recomputed from (poses, disps) --
  // for D3FlowNet that induced flow of the upsampled depth differs from the convex-upsampled F_s by more than
  // mu at depth edges, which marked static pixels "dynamic" (measured with `d3flow overfit`).
  at::Tensor dynamic_flow;
  // At the update's 1/8 grid, optional, [B, E, h, w, 2] in 1/8-grid px: the update's target correspondence minus the
  // pixel grid (what the network asks the DBA for; attached to the graph: L_target, w_target) and the static flow the
  // DBA's poses and depths induce (what it got; detached). Also read by trainer::MeasureAgainstGroundTruth.
  at::Tensor target_flow8;
  at::Tensor static_flow8;
};

struct LossResult {
  at::Tensor total;                           // scalar: weighted sum of the terms
  std::map<std::string, at::Tensor> terms;    // "geo", "flow", "prior_mask", "art_mask": gamma-weighted sums of
                                              // the unweighted terms (scalars, attached to the graph)
};

// ---- individual terms (each returns [B], the per-clip mean) ----

// L_geo_ph. poses [B,N,7], disps [B,N,H,W]; prior weighting when use_prior.
at::Tensor GeometricPhotometricLoss(const ClipInputs& clip, const at::Tensor& poses, const at::Tensor& disps,
                                    double alpha, bool use_prior);
// L_flow_ph with L1 (alpha = 0) of I_i vs I_j warped by the flow [B, E, H, W, 2].
// A flow of the 1/8 grid [B, E, H/8, W/8, 2] (1/8-grid px) at the images' resolution [B, E, H, W, 2] (image px):
// bilinear (align_corners = false, pixel centres), values times 8.
at::Tensor UpsampleFlow8(const at::Tensor& flow8, int64_t H, int64_t W);
at::Tensor FlowPhotometricLoss(const ClipInputs& clip, const at::Tensor& flow);
// Mean binary cross-entropy of sigmoid(mask_logits) [B,E,H,W,C] against a target [B,E,H,W] in {0,1}.
at::Tensor MaskBce(const at::Tensor& mask_logits, const at::Tensor& target);
// M_art = [|p_cam - p_flow|_2 <= threshold]: p_cam, p_flow [..., 2] -> [...] float (no gradient).
at::Tensor ArtificialMask(const at::Tensor& p_cam, const at::Tensor& p_flow, double threshold_px);
// M_art from a residual flow r [B, E, H, W, 2] (px): [|r| <= max(threshold, median_factor x median_{H,W} |r|)],
// the median per (clip, edge); median_factor 0 = the absolute threshold. [B, E, H, W] float, no gradient.
at::Tensor ResidualArtificialMask(const at::Tensor& residual, double threshold_px, double median_factor);
LossOptions::ArtSource ParseArtSource(const std::string& s);  // "flow" | "target"; InvalidArgument otherwise

// The full loss over K = estimates.size() iterations. Throws InvalidArgument for an empty list or bad options,
// c10::Error for mismatched shapes.
LossResult SelfSupervisedLoss(const ClipInputs& clip, const std::vector<Estimate>& estimates,
                              const LossOptions& options);

}  // namespace losses
}  // namespace d3flow
