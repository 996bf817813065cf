// DROID's supervised baseline losses: geodesic pose, residual and induced-flow terms.
#include "core/losses/supervised.h"

#include <cmath>

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace losses {

void SupervisedOptions::Validate() const {
  const char* o = "SupervisedOptions";
  D3FLOW_CHECK_OPTION(w_pose >= 0, o, "w_pose", std::to_string(w_pose));
  D3FLOW_CHECK_OPTION(w_residual >= 0, o, "w_residual", std::to_string(w_residual));
  D3FLOW_CHECK_OPTION(w_flow >= 0, o, "w_flow", std::to_string(w_flow));
  D3FLOW_CHECK_OPTION(gamma > 0 && gamma <= 1, o, "gamma", std::to_string(gamma));
}

at::Tensor GeodesicLoss(const at::Tensor& gt_poses, const at::Tensor& est_poses, const at::Tensor& ii,
                        const at::Tensor& jj, bool fit_scale) {
  using geo::Group;
  const at::Tensor dP = geo::RelativePoses(gt_poses, ii, jj);   // [B, E, 7]
  at::Tensor dG = geo::RelativePoses(est_poses, ii, jj);
  if (fit_scale) {
    // s = argmin sum |s t_G - t_P|^2 per clip (the scale is a label-free nuisance of monocular estimates).
    const at::Tensor tG = dG.slice(-1, 0, 3), tP = dP.slice(-1, 0, 3);
    const at::Tensor s = ((tG * tP).sum({1, 2}) / (tG * tG).sum({1, 2}).clamp_min(1e-8)).detach();
    dG = torch::cat({tG * s.view({-1, 1, 1}), dG.slice(-1, 3, 7)}, -1);
  }
  const at::Tensor d = geo::Log(Group::kSE3, geo::Mul(Group::kSE3, dG, geo::Inv(Group::kSE3, dP)));
  return d.slice(-1, 0, 3).norm(2, -1).mean() + d.slice(-1, 3, 6).norm(2, -1).mean();
}

LossResult SupervisedLoss(const GroundTruth& gt, const std::vector<SupervisedEstimate>& estimates,
                          const at::Tensor& ii, const at::Tensor& jj, const SupervisedOptions& options) {
  options.Validate();
  if (estimates.empty()) throw InvalidArgument("SupervisedLoss: no iterations (estimates is empty)");
  const int64_t K = int64_t(estimates.size());
  at::Tensor coords_gt, valid_gt;
  {
    torch::NoGradGuard no_grad;
    geo::ProjectiveResult r = geo::ProjectiveTransform(gt.poses, gt.disps, gt.intrinsics, ii, jj);
    coords_gt = r.coords;
    valid_gt = r.valid.squeeze(-1);
  }
  auto masked_mean = [](const at::Tensor& v, const at::Tensor& m) { return (v * m).sum() / m.sum().clamp_min(1); };
  at::Tensor pose = torch::zeros({}, gt.poses.options()), res = pose.clone(), flow = pose.clone();
  for (int64_t k = 0; k < K; ++k) {
    const SupervisedEstimate& e = estimates[size_t(k)];
    const double w = std::pow(options.gamma, double(K - 1 - k));
    pose = pose + w * GeodesicLoss(gt.poses, e.poses, ii, jj, options.fit_scale);
    geo::ProjectiveResult r = geo::ProjectiveTransform(e.poses, e.disps, gt.intrinsics, ii, jj);
    const at::Tensor valid = (r.valid.squeeze(-1) * valid_gt).detach();
    flow = flow + w * masked_mean((r.coords - coords_gt).norm(2, -1), valid);
    if (e.target.defined()) res = res + w * masked_mean((e.target - r.coords).norm(2, -1), valid);
  }
  LossResult out;
  out.terms["pose"] = pose;
  out.terms["residual"] = res;
  out.terms["flow"] = flow;
  out.total = options.w_pose * pose + options.w_residual * res + options.w_flow * flow;
  return out;
}

}  // namespace losses
}  // namespace d3flow
