// DROID-SLAM's supervised losses (geodesic pose, flow residual, induced flow), kept as a comparison baseline
// only (`d3flow train --loss supervised`). This is the only loss code that reads ground truth.
//
//   L_pose = sum_k g^(K-1-k) mean_e (|tau_e| + |phi_e|),  (tau, phi) = Log(dG_e dP_e^-1), dP = P_j P_i^-1 (GT),
//            dG = G_j G_i^-1 (estimate, translation optionally rescaled by the least-squares scale to dP)
//   L_res  = sum_k g^(K-1-k) mean_valid |target_k - coords_k|_2      (DROID's residual term)
//   L_flow = sum_k g^(K-1-k) mean_valid |coords(G_k, d_k) - coords(P, d_gt)|_2
//   L      = w_pose L_pose + w_res L_res + w_flow L_flow           (DROID's 10, 0.01, 0.05)
#pragma once

#include <vector>

#include "core/losses/losses.h"

namespace d3flow {
namespace losses {

struct SupervisedOptions {
  double w_pose = 10.0, w_residual = 0.01, w_flow = 0.05;  // each >= 0
  double gamma = 0.9;                                       // in (0, 1]
  bool fit_scale = true;  // monocular: rescale the estimated relative translations to GT (DROID's do_scale)
  void Validate() const;  // InvalidArgument naming the field and the violated constraint
};

struct GroundTruth {
  at::Tensor poses;       // [B, N, 7] T_cw
  at::Tensor disps;       // [B, N, h, w] inverse depth at the estimates' resolution (0 = invalid)
  at::Tensor intrinsics;  // [B, N, 4] at h x w
};

struct SupervisedEstimate {
  at::Tensor poses;   // [B, N, 7]
  at::Tensor disps;   // [B, N, h, w]
  at::Tensor target;  // [B, E, h, w, 2] DBA targets (undefined: no residual term)
};

// Geodesic pose error of one iteration (scalar). ii, jj: [E] int64.
at::Tensor GeodesicLoss(const at::Tensor& gt_poses, const at::Tensor& est_poses, const at::Tensor& ii,
                        const at::Tensor& jj, bool fit_scale);

LossResult SupervisedLoss(const GroundTruth& gt, const std::vector<SupervisedEstimate>& estimates,
                          const at::Tensor& ii, const at::Tensor& jj, const SupervisedOptions& options);

}  // namespace losses
}  // namespace d3flow
