// The learnability probe (`d3flow overfit`): train the self-supervised objective on ONE clip and measure, step by
// step, whether the network learns the right thing -- not only whether the loss goes down.
//
// The trainer side is the production path: ClipLoader without ground truth, MakeModel, SelfSupervisedLoss, Adam,
// the gradient-norm clip. A second ClipLoader opened with ground truth loads the same clip for the measurements
// only; its tensors never reach the loss (test: trainer/overfit_test checks the GT access count of the training
// loader's reader). Measurements on the last update iteration of each step's forward:
//   * static-flow EPE: the flow induced by the estimated poses + depths against the flow induced by the GT poses +
//     GT depths, over pixels with valid GT depth that are static (GT dynamic mask) and land inside frame j, every
//     edge of the clip; reported in pixels of the 1/8 feature grid (= image-resolution EPE / 8, where the update
//     operator works) and in image pixels. The same for the initialisation (init poses, disparity 1).
//   * pose error of the DBA output: poses relative to frame 0 (T_k T_0^-1), the estimate scaled by
//     |t_gt(1)| / |t_est(1)| (frames 0-1 carry the mono gauge and scale), mean over frames 1..N-1 of the rotation
//     angle (deg) and the translation error (metres; and relative to |t_gt|). The same for the epipolar init.
//   * dynamic-mask IoU: pixels with M_d = sigmoid(mask logits) < 0.5 (M_d = 1 static) against GT dynamic pixels of
//     the edges' source frames (NaN when the clip has no GT mover).
#pragma once

#include <limits>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "core/losses/losses.h"
#include "trainer/data.h"
#include "trainer/model.h"

namespace d3flow {
namespace train {

struct OverfitOptions {
  std::vector<ShardSpec> shards;     // the clip's shard (the first clip start of the sampler's order is used)
  int64_t clip_index = 0;            // global sample index of the clip
  ClipOptions clip;                  // augmentation is forced off (one fixed clip)
  ModelOptions model;
  losses::LossOptions loss_options;
  int64_t steps = 300;
  double lr = 2.5e-4;                // OneCycle max lr (cosine)
  double pct_start = 0.05;           // OneCycle warm-up share of `steps` (short runs from trained weights want more)
  double clip_grad = 2.5;
  int measure_every = 1;             // measure every k steps (and always at the first and the last)
  std::string device = "auto";       // auto | cpu | cuda
  uint64_t seed = 0;
  std::string init;                  // optional: start from a checkpoint (train::InitModel)
  std::string log_csv;               // per-measured-step CSV (see OverfitRecord)
  int threads = 0;
  bool progress = true;
  void Validate() const;             // InvalidArgument naming the field
};

// Ground-truth-based measurements of one forward (last iteration).
struct LearnMeasure {
  double epe8 = 0, epe_px = 0;         // static-flow EPE: 1/8-grid px, image px
  double rot_deg = 0, trans_m = 0;     // pose error of frames 1..N-1 relative to frame 0 (mean)
  double trans_rel = 0;                // trans_m / mean |t_gt|
  double mask_iou = 0;                 // NaN without GT movers
  double dynamic_fraction = 0;         // share of pixels with M_d < 0.5
  // Mean M_d (1 = static) over the GT-dynamic and over the GT-static pixels of the edges' source frames (NaN without
  // GT movers / without a mask). Tells an undecided mask (movers near 0.5: the prior and artificial-mask targets
  // disagreeing there) from one that marks the movers but stays above the 0.5 of the IoU.
  double mask_mean_dynamic = std::numeric_limits<double>::quiet_NaN();
  double mask_mean_static = std::numeric_limits<double>::quiet_NaN();
  int64_t pixels = 0;                  // pixels counted in the EPE
  // Magnitude of the estimate's static flow against the GT's over the same pixels: sum |F_s| / sum |F_s,gt|
  // (1 = right size; < 1: the estimate moves too little -- what the EPE, a mean error, does not tell apart).
  double flow_ratio = 0;
  // The same ratio at the update's 1/8 grid (GT sampled at the centres of the 8x8 cells, same GT weights): of the
  // update's target flow (the correspondences the network asks for) and of the DBA's induced static flow (what the
  // poses and depths deliver). target_ratio8 near 1 with static_ratio8 well below: the DBA, not the matching, keeps
  // the flow short. NaN when the estimate carries no 1/8 diagnostics (the tiny model).
  double target_ratio8 = std::numeric_limits<double>::quiet_NaN();
  double static_ratio8 = std::numeric_limits<double>::quiet_NaN();
  // The dynamic flow F_d (image px) the artificial mask is made of (M_art = [|F_d| <= mu]): its mean magnitude over
  // the GT movers and over the other pixels of the edges' source frames, and the IoU of M_art's dynamic pixels
  // (|F_d| > mu) with the GT movers. Tells whether M_art can separate the movers from the static objects that the
  // object prior also marks. NaN without F_d or without GT movers.
  double fd_mean_dynamic = std::numeric_limits<double>::quiet_NaN();
  double fd_mean_static = std::numeric_limits<double>::quiet_NaN();
  double art_iou = std::numeric_limits<double>::quiet_NaN();
  // The same from the update's target instead of F_d, at the 1/8 grid (GT movers sampled at the cell centres): the
  // residual |T - F_s| between the correspondences the network asks for (target_flow8) and the static flow the DBA's
  // poses and depths induce (static_flow8), in image px (x8), its means over the movers and elsewhere, and the IoU
  // of [|T - F_s| > mu] with the movers -- the motion-segmentation cue M_art would give with the target as p_flow.
  double tres_mean_dynamic = std::numeric_limits<double>::quiet_NaN();
  double tres_mean_static = std::numeric_limits<double>::quiet_NaN();
  double target_art_iou = std::numeric_limits<double>::quiet_NaN();
  // |F_s - F_s,gt| over the GT movers (image px; valid GT depth, landing inside frame j): how far the estimate's
  // static flow there is from the flow the camera motion alone induces. Large while |T - F_s| is small on the movers:
  // the DBA's per-pixel depth has absorbed the movers' own motion into the "static" flow. NaN without GT movers.
  double static_epe_movers_px = std::numeric_limits<double>::quiet_NaN();
};

struct OverfitRecord {
  int64_t step = 0;
  double loss = 0;
  std::map<std::string, double> terms;  // geo, flow, prior_mask, art_mask (gamma-weighted, unweighted by lambda)
  LearnMeasure m;
};

struct OverfitResult {
  LearnMeasure init;                    // initialisation (init poses, disparity 1, mask logit init)
  std::vector<OverfitRecord> records;   // measured steps
  int64_t gt_reads_by_training = 0;     // OpenGroundTruth calls of the training loader's readers (must be 0)
  double seconds_per_step = 0;
  std::string device;
};

// The measurements of one set of estimates against ground truth (exposed for tests).
//   poses [B,N,7], disps [B,N,H,W] at the images' resolution, mask_logits [B,E,H,W,C] (may be undefined),
//   gt_poses [B,N,7], gt_disps [B,N,H,W] (0 invalid), gt_dynamic [B,N,H,W] (1 dynamic; may be undefined).
//   target_flow8 / static_flow8 [B,E,H/8,W/8,2] (1/8-grid px; optional): the *_ratio8 fields.
//   dynamic_flow [B,E,H,W,2] (image px; optional) with M_art's threshold mu (px): the fd_* and art_iou fields.
LearnMeasure MeasureAgainstGroundTruth(const at::Tensor& poses, const at::Tensor& disps, const at::Tensor& mask_logits,
                                       const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj,
                                       const at::Tensor& gt_poses, const at::Tensor& gt_disps,
                                       const at::Tensor& gt_dynamic,
                                       const at::Tensor& target_flow8 = at::Tensor(),
                                       const at::Tensor& static_flow8 = at::Tensor(),
                                       const at::Tensor& dynamic_flow = at::Tensor(), double art_threshold_px = 0.5);

OverfitResult RunOverfit(const OverfitOptions& options);

}  // namespace train
}  // namespace d3flow
