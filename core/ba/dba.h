// The dense bundle-adjustment (DBA) layer of DROID-SLAM with D3Flow's mask weighting (paper §3.3).
//
// Energy over edges (i, j) of the frame graph and pixels p of frame i (at 1/8 resolution):
//   E(G, d) = sum_ij sum_p || p*_ij - Pi(G_j G_i^-1 Pi^-1(p, d_i)) ||^2_{W_ij},  W_ij = diag(s * valid * w_d),
// with the targets p*_ij = p_ij + r_s (coords + static-flow residual), s = weight_scale (DROID's 0.001) and the
// D3Flow weight w_d = sigmoid(w - (1 - M_d) * eta_mask) (MaskedWeight below; M_d: 1 = static, 0 = dynamic).
// One Gauss-Newton step linearises coords with the analytic Jacobians of geo::ProjectiveTransform (left
// perturbations of T_i, T_j; disparity d_i), and solves
//   [ B   E ] [dxi]   [v]
//   [ E^T C ] [dz ] = [w]    with C diagonal (one entry per pixel of every source frame),
// by the Schur complement S = B - E C^-1 E^T, S dxi = v - E C^-1 w (Cholesky), dz = C^-1 (w - E^T dxi).
// Damping (DROID): B += diag(ep + lm * diag(B)); C += eta (GraphAgg's per-pixel damping) + 1e-7.
// Gauge: the first `fixedp` frames keep their poses. Updates: T <- Exp(dxi) T (geo::Retr), d <- d + dz, then
// DROID's clamps: d > max_disp -> 0, d >= min_disp. Only source frames (unique(ii)) get depth updates.
// A failed Cholesky (not positive definite) leaves that batch's poses unchanged (DROID's CholeskySolver).
//
// Everything is batched torch ops: it runs on CPU or CUDA tensors and autograd flows through H, b and the
// solve into target, weight, eta, disps and poses (tangent-space gradients, core/geometry/lie.h).
//
// Layout (DROID-SLAM's): the system is assembled per edge k = (i, j) (ba_assembly.h: 6x6 blocks Hii, Hij, Hji, Hjj,
// vi, vj and, per pixel of frame i, the 6-vectors Ei_k, Ej_k, C_k, w_k). E is never materialised densely: every
// source frame m (unique(ii)) gets the list of free poses its edges touch (m itself and the jj of its edges,
// duplicates merged), E's rows for m are stacked into a [slots * 6, hw] block, and
//   S = B - sum_m E_m C_m^-1 E_m^T   is scattered block by block (pairs of edges sharing source m) into the
// 6P x 6P matrix of free poses; y = v - sum_m E_m C_m^-1 w_m;  dz_m = C_m^-1 (w_m - E_m^T dxi).
// Cost: sum_m (6 slots_m)^2 hw for S instead of (6P)^2 * M hw with the dense E. The per-edge terms come from
// ATen ops (differentiable, any device) or, for CUDA tensors with no gradient required, a CUDA kernel (one thread
// block per edge, core/ba/cuda). DenseBAStepReference keeps the dense-E path as the reference for tests/bench.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

namespace d3flow {
namespace ba {

struct Options {
  int64_t fixedp = 1;          // number of leading frames whose poses are held fixed (gauge), >= 0
  double lm = 1e-4;            // Levenberg-Marquardt factor on diag(B), >= 0 (frontend 1e-4, global BA 1e-5)
  double ep = 0.1;             // constant pose damping, >= 0 (frontend 0.1, global BA 1e-2)
  double weight_scale = 1e-3;  // DROID's 0.001 * weight, > 0
  double min_disp = 1e-3;      // disparity clamp, >= 0
  double max_disp = 10.0;      // disparities above are reset to 0 (DROID), > min_disp
  // Opt-in: the no-grad planned step (Backend::kAuto) runs the fused step of core/ba/fused_step.h -- on CUDA a few
  // custom kernels per step instead of ~450 ATen ops, on the CPU the same arithmetic in host loops -- equal to the
  // default path to rounding. Ignored with gradients, by MotionOnlyBAStep and for more than kFusedMaxFreePoses (32)
  // free poses (the default step then). (SlamOptions::dba_fused.)
  bool fused_step = false;
  // Throws d3flow::InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

// w_d = sigmoid(w - (1 - M_d) * eta_mask). confidence_logits, mask: [..., 2] (same shape, any device).
at::Tensor MaskedWeight(const at::Tensor& confidence_logits, const at::Tensor& mask, double eta_mask = 10.0);

// One full DBA step over poses and depths.
//   target:     [B, E, h, w, 2] target pixel coordinates in frame jj of the pixels of frame ii
//   weight:     [B, E, h, w, 2] per-component weights w_d (>= 0)
//   eta:        [B, N, h, w] per-pixel depth damping (undefined = 0)
//   poses:      [B, N, 7] SE3 T_cw;  disps: [B, N, h, w] inverse depth;  intrinsics: [B, N, 4] (fx fy cx cy, 1/8)
//   ii, jj:     [E] int64 edge lists (any device; moved to the data's device)
// Returns the updated (poses, disps). All float tensors: one dtype (float32/float64), one device.
std::pair<at::Tensor, at::Tensor> DenseBAStep(const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses,
                                              const at::Tensor& disps, const at::Tensor& intrinsics,
                                              const at::Tensor& ii, const at::Tensor& jj, const Options& opts);

// Which implementation runs a step; all give the same result to rounding.
enum class Backend {
  kAuto,            // sparse Schur solve; CUDA kernel assembly when the tensors are CUDA, this build has the kernel
                    // and no gradient is required (GradMode off or no input requires grad), ATen assembly otherwise
  kSparseATen,      // sparse Schur solve, ATen assembly (differentiable, any device)
  kSparseKernel,    // sparse Schur solve, CUDA kernel assembly; throws c10::Error unless CUDA tensors + kernel build
                    // (never differentiable: use it under NoGradGuard)
  kDenseReference,  // the dense-E path ([B, 6P, M hw] E, one big matmul): reference for tests and the benchmark
};

// DenseBAStep with an explicit backend (DenseBAStep above = Backend::kAuto).
std::pair<at::Tensor, at::Tensor> DenseBAStep(const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses,
                                              const at::Tensor& disps, const at::Tensor& intrinsics,
                                              const at::Tensor& ii, const at::Tensor& jj, const Options& opts,
                                              Backend backend);
// = DenseBAStep(..., Backend::kDenseReference).
std::pair<at::Tensor, at::Tensor> DenseBAStepReference(const at::Tensor& target, const at::Tensor& weight,
                                                       const at::Tensor& eta, const at::Tensor& poses,
                                                       const at::Tensor& disps, const at::Tensor& intrinsics,
                                                       const at::Tensor& ii, const at::Tensor& jj,
                                                       const Options& opts);

// The index structure of DenseBAStep for fixed edges (ii, jj), frame count N and Options::fixedp, built once for
// several steps over the same graph (the SLAM's Ba loop): the host edge check, the sparse Schur layout and the
// scatter indices, copied to `device` in one transfer. Immutable; cheap to copy (shared).
struct StepPlanData;
struct StepPlan {
  std::shared_ptr<const StepPlanData> data;
  int64_t num_edges() const;
};
// ii, jj: [E] int64 (any device; read back to the host once when on a device). Throws like DenseBAStep on indices
// outside [0, n).
StepPlan MakeStepPlan(const at::Tensor& ii, const at::Tensor& jj, int64_t n, int64_t fixedp, const c10::Device& device);

// DenseBAStep over a plan (opts.fixedp must equal the plan's; N = the plan's n). Same result as DenseBAStep with the
// plan's edges, to rounding. Without gradients (GradMode off or no input requiring grad; Backend kAuto/kSparseATen/
// kSparseKernel) it takes the no-grad path: in-place scatters into preallocated blocks, the pose update of the free
// frames in one host loop (CPU) or one CUDA kernel (ba::RetractPosesCuda) instead of geo::Retr's small ops, the
// disparity clamps in place. With gradients it runs the differentiable sparse step unchanged. DenseBAStep(..., ii,
// jj, ...) builds a plan per call and dispatches the same way.
std::pair<at::Tensor, at::Tensor> DenseBAStep(const StepPlan& plan, const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses, const at::Tensor& disps,
                                              const at::Tensor& intrinsics, const Options& opts,
                                              Backend backend = Backend::kAuto);

// For ba::StepGraphCache (step_graphs.h), which replays a captured plan with the device index tensors of later plans
// of the same shape copied into its own buffers:
//   PlanShape: {n, fixedp, e, P, fixed, M, nmax} -- every size the no-grad step's tensors take from the plan.
//   PlanIndexTensors: the plan's device index tensors in a fixed order (ii, jj, kx, kk, ez_slot, slot_pose,
//     pair_idx, hidx, vidx); empty when e == 0. Their sizes follow from PlanShape.
//   PlanWithIndexTensors: a copy of the plan whose device index tensors are `index` (same order, sizes and dtype:
//     checked), the host edge lists and the shape kept. The step reads `index` by address.
std::vector<int64_t> PlanShape(const StepPlan& plan);
std::vector<at::Tensor> PlanIndexTensors(const StepPlan& plan);
StepPlan PlanWithIndexTensors(const StepPlan& plan, const std::vector<at::Tensor>& index);

// Motion-only step: the same energy with the depths held fixed (poses only; DROID's motion-only BA used by the
// trajectory filler). Returns the updated poses [B, N, 7].
at::Tensor MotionOnlyBAStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, const Options& opts);
// With an explicit backend (the pose system has no E; kSparse* assemble per edge, kDenseReference is the original
// all-pixels matmul; kAuto uses the kernel under the same conditions as DenseBAStep).
at::Tensor MotionOnlyBAStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, const Options& opts, Backend backend);

}  // namespace ba
}  // namespace d3flow
