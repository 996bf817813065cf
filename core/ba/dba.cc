// Dense bundle adjustment: linearisation, Schur-complement solve (sparse per-edge layout, and the dense-E
// reference) and retraction in batched torch ops.
#include "core/ba/dba.h"

#include <algorithm>
#include <optional>
#include <vector>

#include <ATen/record_function.h>
#include <c10/core/impl/DeviceGuardImplInterface.h>
#include <torch/torch.h>

#include "core/ba/ba_assembly.h"
#include "core/ba/fused_step.h"

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "core/ops/device_memory.h"

namespace d3flow {
namespace ba {

void Options::Validate() const {
  D3FLOW_CHECK_OPTION(fixedp >= 0, "ba::Options", "fixedp", std::to_string(fixedp));
  D3FLOW_CHECK_OPTION(lm >= 0, "ba::Options", "lm", std::to_string(lm));
  D3FLOW_CHECK_OPTION(ep >= 0, "ba::Options", "ep", std::to_string(ep));
  D3FLOW_CHECK_OPTION(weight_scale > 0, "ba::Options", "weight_scale", std::to_string(weight_scale));
  D3FLOW_CHECK_OPTION(min_disp >= 0, "ba::Options", "min_disp", std::to_string(min_disp));
  D3FLOW_CHECK_OPTION(max_disp > min_disp, "ba::Options", "max_disp", std::to_string(max_disp));
}

at::Tensor MaskedWeight(const at::Tensor& confidence_logits, const at::Tensor& mask, double eta_mask) {
  return at::sigmoid(confidence_logits - (1.0 - mask) * eta_mask);
}

namespace {

constexpr int64_t kD = 6;  // se3 tangent size

// Names the parts of a step as RecordFunction user scopes ("dba::layout", "dba::assembly", "dba::schur",
// "dba::solve", "dba::retract", "dba::disps") so that an observer of USER_SCOPE can attribute the dispatcher ops
// to them (tests/core/ba/dba_ops_test.cc). Off (no USER_SCOPE callback): one check per part. The profile's
// observer (core/slam/profile.cc) listens to FUNCTION scopes only and does not count these.
class Part {
 public:
  void Begin(const char* name) {
    rf_.reset();
    rf_.emplace(at::RecordScope::USER_SCOPE);
    if (rf_->isActive()) ::at::detail::record_function_with_scope(*rf_, name, c10::ArrayRef<const c10::IValue>{});
  }
  void End() { rf_.reset(); }

 private:
  std::optional<at::RecordFunction> rf_;
};

struct System {
  at::Tensor H;   // [B, P*D, P*D] pose block (gauge frames removed)
  at::Tensor v;   // [B, P*D]
  at::Tensor E;   // [B, P*D, M*hw] pose-depth coupling (full step only)
  at::Tensor C;   // [B, M*hw] diagonal depth block
  at::Tensor w;   // [B, M*hw] depth right-hand side
  at::Tensor kx;  // [M] source frames whose depths are variables
  int64_t P = 0, M = 0;
};

void CheckInputs(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses, const at::Tensor& disps,
                 const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj, const Options& opts) {
  opts.Validate();
  TORCH_CHECK(disps.dim() == 4, "DBA: disps must be [B, N, h, w], got ", disps.sizes());
  const int64_t b = disps.size(0), n = disps.size(1), h = disps.size(2), w = disps.size(3);
  TORCH_CHECK(poses.dim() == 3 && poses.size(0) == b && poses.size(1) == n && poses.size(2) == 7,
              "DBA: poses must be [B, N, 7] = [", b, ", ", n, ", 7], got ", poses.sizes());
  TORCH_CHECK(intrinsics.dim() == 3 && intrinsics.size(0) == b && intrinsics.size(1) == n && intrinsics.size(2) == 4,
              "DBA: intrinsics must be [B, N, 4], got ", intrinsics.sizes());
  TORCH_CHECK(ii.dim() == 1 && jj.dim() == 1 && ii.size(0) == jj.size(0), "DBA: ii, jj must be [E], got ",
              ii.sizes(), " and ", jj.sizes());
  const int64_t e = ii.size(0);
  const std::vector<int64_t> edge_shape{b, e, h, w, 2};
  TORCH_CHECK(target.sizes() == at::IntArrayRef(edge_shape), "DBA: target must be [B, E, h, w, 2], got ",
              target.sizes());
  TORCH_CHECK(weight.sizes() == at::IntArrayRef(edge_shape), "DBA: weight must be [B, E, h, w, 2], got ",
              weight.sizes());
  for (const auto* t : {&target, &weight, &poses, &intrinsics}) {
    TORCH_CHECK(t->scalar_type() == disps.scalar_type() && t->device() == disps.device(),
                "DBA: all float inputs must share disps' dtype ", disps.scalar_type(), " and device ", disps.device());
  }
  // The index range is checked on the host copies (MakeEdgeIndices), without a device synchronisation.
}

// The edge lists on the host (int64, contiguous; checked to lie in [0, n)) and on disps' device. Host inputs (the
// SLAM's) move with one non-blocking pinned copy each; device inputs (the trainer's) are read back once.
struct EdgeIndices {
  at::Tensor ii_host, jj_host, ii, jj;
};
EdgeIndices MakeEdgeIndices(const at::Tensor& ii_in, const at::Tensor& jj_in, int64_t n, const c10::Device& dev) {
  EdgeIndices r;
  r.ii_host = ii_in.to(at::kCPU, at::kLong).contiguous();
  r.jj_host = jj_in.to(at::kCPU, at::kLong).contiguous();  // shapes: CheckInputs
  const int64_t* pi = r.ii_host.data_ptr<int64_t>();
  const int64_t* pj = r.jj_host.data_ptr<int64_t>();
  for (int64_t k = 0; k < r.ii_host.size(0); ++k) {
    TORCH_CHECK(pi[k] >= 0 && pi[k] < n && pj[k] >= 0 && pj[k] < n, "DBA: edge indices must be in [0, N = ", n,
                "), edge ", k, " is (", pi[k], ", ", pj[k], ")");
  }
  r.ii = ii_in.device() == dev && ii_in.scalar_type() == at::kLong ? ii_in : ops::HostToDevice(r.ii_host, dev);
  r.jj = jj_in.device() == dev && jj_in.scalar_type() == at::kLong ? jj_in : ops::HostToDevice(r.jj_host, dev);
  return r;
}

System AssembleDense(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses, const at::Tensor& disps,
                const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj, const Options& opts,
                bool with_depth) {
  const int64_t b = disps.size(0), n = disps.size(1), h = disps.size(2), wd = disps.size(3), hw = h * wd;
  const int64_t e = ii.size(0);
  auto pt = geo::ProjectiveTransform(poses, disps, intrinsics, ii, jj, /*jacobian=*/true);
  auto r = (target - pt.coords).reshape({b, e, hw * 2, 1});
  auto wt = (opts.weight_scale * pt.valid * weight).reshape({b, e, hw * 2, 1});
  auto Ji = pt.Ji.reshape({b, e, hw * 2, kD});
  auto Jj = pt.Jj.reshape({b, e, hw * 2, kD});
  auto wJiT = (wt * Ji).transpose(2, 3);  // [B, E, D, 2hw]
  auto wJjT = (wt * Jj).transpose(2, 3);
  auto opt = disps.options();

  System s;
  s.P = n - std::min<int64_t>(opts.fixedp, n);
  const int64_t fixed = n - s.P;
  // Pose blocks over all N frames, then drop the gauge frames (equivalent to DROID's safe_scatter).
  auto H = at::zeros({b, n * n, kD, kD}, opt)
               .index_add(1, ii * n + ii, at::matmul(wJiT, Ji))
               .index_add(1, ii * n + jj, at::matmul(wJiT, Jj))
               .index_add(1, jj * n + ii, at::matmul(wJjT, Ji))
               .index_add(1, jj * n + jj, at::matmul(wJjT, Jj));
  H = H.reshape({b, n, n, kD, kD}).slice(1, fixed).slice(2, fixed);
  s.H = H.permute({0, 1, 3, 2, 4}).reshape({b, s.P * kD, s.P * kD});
  auto v = at::zeros({b, n, kD}, opt)
               .index_add(1, ii, at::matmul(wJiT, r).squeeze(-1))
               .index_add(1, jj, at::matmul(wJjT, r).squeeze(-1));
  s.v = v.slice(1, fixed).reshape({b, s.P * kD});
  if (!with_depth) return s;

  auto uniq = at::_unique2(ii, /*sorted=*/true, /*return_inverse=*/true, /*return_counts=*/false);
  s.kx = std::get<0>(uniq);
  auto kk = std::get<1>(uniq);
  s.M = s.kx.size(0);
  auto Jz = pt.Jz.reshape({b, e, hw, 2});
  auto wv = wt.reshape({b, e, hw, 2});
  auto rv = r.reshape({b, e, hw, 2});
  auto Ei = (wJiT.reshape({b, e, kD, hw, 2}) * Jz.unsqueeze(2)).sum(-1);  // [B, E, D, hw]
  auto Ej = (wJjT.reshape({b, e, kD, hw, 2}) * Jz.unsqueeze(2)).sum(-1);
  auto E = at::zeros({b, n * s.M, kD, hw}, opt).index_add(1, ii * s.M + kk, Ei).index_add(1, jj * s.M + kk, Ej);
  E = E.reshape({b, n, s.M, kD, hw}).slice(1, fixed);
  s.E = E.permute({0, 1, 3, 2, 4}).reshape({b, s.P * kD, s.M * hw});
  s.C = at::zeros({b, s.M, hw}, opt).index_add(1, kk, (wv * Jz * Jz).sum(-1)).reshape({b, s.M * hw});
  s.w = at::zeros({b, s.M, hw}, opt).index_add(1, kk, (wv * rv * Jz).sum(-1)).reshape({b, s.M * hw});
  return s;
}

at::Tensor Damp(const at::Tensor& H, const Options& opts) {
  return H + at::diag_embed(opts.ep + opts.lm * H.diagonal(0, -2, -1));
}

// Solves S x = y per batch by Cholesky; batches whose S is not positive definite get x = 0 (DROID).
// The two triangular solves are written out instead of at::cholesky_solve: that op reads its info flag back to the
// host (`bench-slam --profile` named it as the source of the DBA's host syncs: "aten::cholesky_solve>aten::item>
// aten::_local_scalar_dense", one per step), while the triangular solves check nothing -- the failed factorisations
// are already handled by `ok` -- and so never wait for the device.
at::Tensor CholeskySolve(const at::Tensor& S, const at::Tensor& y) {
  geo::EnsureCudaLinalgLoaded(S);
  auto res = at::linalg_cholesky_ex(S, /*upper=*/false, /*check_errors=*/false);
  auto ok = (std::get<1>(res) == 0).to(S.scalar_type());  // [B]
  auto eye = at::eye(S.size(-1), S.options()).expand_as(S);
  auto L = at::where(ok.view({-1, 1, 1}) > 0, std::get<0>(res), eye);
  auto z = at::linalg_solve_triangular(L, y.unsqueeze(-1), /*upper=*/false);     // L z = y
  auto x = at::linalg_solve_triangular(L.transpose(-1, -2), z, /*upper=*/true);  // L^T x = z
  return x.squeeze(-1) * ok.view({-1, 1});
}

at::Tensor RetractPoses(const at::Tensor& poses, const at::Tensor& dx, int64_t P) {
  const int64_t b = poses.size(0), n = poses.size(1);
  auto full = at::cat({at::zeros({b, n - P, kD}, poses.options()), dx.reshape({b, P, kD})}, 1);
  return geo::Retr(geo::Group::kSE3, poses, full);
}


// ---- sparse layout ------------------------------------------------------------------------------------------

// Index structure of the sparse Schur complement; depends only on (ii, jj, N, fixedp).
// Source frame m = kx[m] has slots 0..size_m-1: the free poses its edges touch (the source itself, then the jj of
// its edges in edge order, duplicates merged), padded to nmax slots.
struct SparseLayout {
  int64_t n = 0, P = 0, fixed = 0, M = 0, nmax = 0;
  at::Tensor kx;         // [M] source frames (sorted unique ii)
  at::Tensor kk;         // [E] group of every edge
  at::Tensor ez_slot;    // [2E] row of Ei_k, Ej_k in the padded [M * nmax + 1] slot list (last: fixed pose, dropped)
  at::Tensor slot_pose;  // [M * nmax] free-pose index (pose - fixed) of every slot, P for an empty slot
  at::Tensor pair_idx;   // [M * nmax * nmax] destination of slot pair (r, s) of group m in [P * P + 1] (last: dropped)
  // With scatter (the no-grad step): destinations of the per-edge terms among the free poses.
  at::Tensor hidx;       // [4E] block (Hii, Hij, Hji, Hjj of edge k) in [P * P + 1] (last: a fixed pose, dropped)
  at::Tensor vidx;       // [2E] row (vi, vj of edge k) in [P + 1] (last: a fixed pose, dropped)
};

at::Tensor ToDevice(const std::vector<int64_t>& v, const at::Device& dev) {
  return ops::HostToDevice(at::tensor(v, at::TensorOptions().dtype(at::kLong)), dev);
}

// ii_c, jj_c: the host edge lists (EdgeIndices); the index tensors go to `dev`.
SparseLayout MakeLayout(const at::Tensor& ii_c, const at::Tensor& jj_c, int64_t n, int64_t fixedp,
                        const c10::Device& dev, bool with_scatter = false) {
  const int64_t e = ii_c.numel();
  const int64_t* ii = ii_c.data_ptr<int64_t>();
  const int64_t* jj = jj_c.data_ptr<int64_t>();
  SparseLayout L;
  L.n = n;
  L.P = n - std::min<int64_t>(fixedp, n);
  L.fixed = n - L.P;
  std::vector<int64_t> group_of(n, -1), kx;
  for (int64_t k = 0; k < e; ++k) group_of[ii[k]] = 0;
  for (int64_t f = 0; f < n; ++f)
    if (group_of[f] == 0) group_of[f] = static_cast<int64_t>(kx.size()), kx.push_back(f);
  L.M = static_cast<int64_t>(kx.size());
  std::vector<std::vector<int64_t>> slots(L.M);
  auto slot_of = [&](int64_t m, int64_t pose) -> int64_t {
    if (pose < L.fixed) return -1;
    auto& s = slots[m];
    auto it = std::find(s.begin(), s.end(), pose);
    if (it != s.end()) return it - s.begin();
    s.push_back(pose);
    return static_cast<int64_t>(s.size()) - 1;
  };
  std::vector<int64_t> kk(e), si(e), sj(e);
  for (int64_t m = 0; m < L.M; ++m) slot_of(m, kx[m]);
  for (int64_t k = 0; k < e; ++k) {
    const int64_t m = group_of[ii[k]];
    kk[k] = m;
    si[k] = slot_of(m, ii[k]);
    sj[k] = slot_of(m, jj[k]);
  }
  for (const auto& s : slots) L.nmax = std::max<int64_t>(L.nmax, static_cast<int64_t>(s.size()));
  const int64_t nm = L.nmax, ns = L.M * nm;
  std::vector<int64_t> ez_slot(2 * e), slot_pose(ns, L.P), pair_idx(ns * nm, L.P * L.P);
  for (int64_t k = 0; k < e; ++k) {
    ez_slot[2 * k + 0] = si[k] < 0 ? ns : kk[k] * nm + si[k];
    ez_slot[2 * k + 1] = sj[k] < 0 ? ns : kk[k] * nm + sj[k];
  }
  for (int64_t m = 0; m < L.M; ++m) {
    const auto& s = slots[m];
    const int64_t sz = static_cast<int64_t>(s.size());
    for (int64_t r = 0; r < sz; ++r) {
      slot_pose[m * nm + r] = s[r] - L.fixed;
      for (int64_t c = 0; c < sz; ++c) pair_idx[(m * nm + r) * nm + c] = (s[r] - L.fixed) * L.P + (s[c] - L.fixed);
    }
  }
  std::vector<int64_t> hidx, vidx;
  if (with_scatter) {
    hidx.resize(4 * e), vidx.resize(2 * e);
    auto block = [&](int64_t a, int64_t c) {
      return a < L.fixed || c < L.fixed ? L.P * L.P : (a - L.fixed) * L.P + (c - L.fixed);
    };
    for (int64_t k = 0; k < e; ++k) {
      hidx[4 * k + 0] = block(ii[k], ii[k]);
      hidx[4 * k + 1] = block(ii[k], jj[k]);
      hidx[4 * k + 2] = block(jj[k], ii[k]);
      hidx[4 * k + 3] = block(jj[k], jj[k]);
      vidx[2 * k + 0] = ii[k] < L.fixed ? L.P : ii[k] - L.fixed;
      vidx[2 * k + 1] = jj[k] < L.fixed ? L.P : jj[k] - L.fixed;
    }
  }
  // One host-to-device copy for all index lists.
  std::vector<int64_t> all;
  all.reserve(kx.size() + kk.size() + ez_slot.size() + slot_pose.size() + pair_idx.size() + hidx.size() +
              vidx.size());
  for (const auto* v : {&kx, &kk, &ez_slot, &slot_pose, &pair_idx, &hidx, &vidx})
    all.insert(all.end(), v->begin(), v->end());
  auto packed = ToDevice(all, dev);
  int64_t off = 0;
  auto take = [&](const std::vector<int64_t>& v) {
    auto t = packed.slice(0, off, off + static_cast<int64_t>(v.size()));
    off += static_cast<int64_t>(v.size());
    return t;
  };
  L.kx = take(kx);
  L.kk = take(kk);
  L.ez_slot = take(ez_slot);
  L.slot_pose = take(slot_pose);
  L.pair_idx = take(pair_idx);
  if (with_scatter) {
    L.hidx = take(hidx);
    L.vidx = take(vidx);
  }
  return L;
}

// Pose block [B, 6P, 6P] and right-hand side [B, 6P] of the free poses (frames >= fixed) from the per-edge terms.
std::pair<at::Tensor, at::Tensor> PoseSystem(const EdgeTerms& t, const at::Tensor& ii, const at::Tensor& jj,
                                             int64_t n, int64_t fixed) {
  const int64_t b = t.H.size(0), e = t.H.size(1), P = n - fixed;
  auto hidx = at::stack({ii * n + ii, ii * n + jj, jj * n + ii, jj * n + jj}, 1).reshape({4 * e});
  auto H = at::zeros({b, n * n, kD, kD}, t.H.options()).index_add(1, hidx, t.H.reshape({b, 4 * e, kD, kD}));
  H = H.reshape({b, n, n, kD, kD}).slice(1, fixed).slice(2, fixed);
  H = H.permute({0, 1, 3, 2, 4}).reshape({b, P * kD, P * kD});
  auto vidx = at::stack({ii, jj}, 1).reshape({2 * e});
  auto v = at::zeros({b, n, kD}, t.v.options()).index_add(1, vidx, t.v.reshape({b, 2 * e, kD}));
  return {H, v.slice(1, fixed).reshape({b, P * kD})};
}

bool NeedsGrad(std::initializer_list<const at::Tensor*> ts) {
  if (!at::GradMode::is_enabled()) return false;
  for (const auto* t : ts)
    if (t->defined() && t->requires_grad()) return true;
  return false;
}

bool UseKernel(Backend backend, const at::Tensor& disps, bool needs_grad) {
  if (backend == Backend::kSparseKernel) {
    TORCH_CHECK(HaveAssemblyKernel(), "DBA: Backend::kSparseKernel needs a build with D3FLOW_WITH_CUDA=ON");
    TORCH_CHECK(disps.is_cuda(), "DBA: Backend::kSparseKernel needs CUDA tensors, got ", disps.device());
    return true;
  }
  return backend == Backend::kAuto && disps.is_cuda() && HaveAssemblyKernel() && !needs_grad;
}

EdgeTerms AssembleEdges(bool kernel, const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                        const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                        const at::Tensor& jj, const Options& opts, bool with_depth) {
  if (kernel) return AssembleEdgesCuda(target, weight, poses, disps, intrinsics, ii, jj, opts.weight_scale, with_depth);
  return AssembleEdgesATen(target, weight, poses, disps, intrinsics, ii, jj, opts.weight_scale, with_depth);
}

// The pose-depth coupling of every source frame, stacked per slot (Epad: [B, M, nmax * 6, hw]), and its Schur blocks
// E_m C_m^-1 E_m^T per slot pair (Sg: [B, M * nmax * nmax, 6, 6]); Q = C^-1 [B, M, hw]. Differentiable (both steps).
std::pair<at::Tensor, at::Tensor> SlotCoupling(const EdgeTerms& t, const SparseLayout& L, const at::Tensor& Q) {
  const int64_t b = Q.size(0), hw = Q.size(2), e = t.Ez.size(1), nm = L.nmax, ns = L.M * nm;
  auto Epad = at::zeros({b, ns + 1, kD, hw}, Q.options())
                  .index_add_(1, L.ez_slot, t.Ez.reshape({b, 2 * e, kD, hw}))
                  .narrow(1, 0, ns)
                  .view({b, L.M, nm * kD, hw});
  auto Sg = at::matmul(Epad * Q.unsqueeze(2), Epad.transpose(-1, -2));  // [B, M, nmax*6, nmax*6]
  Sg = Sg.view({b, L.M, nm, kD, nm, kD}).permute({0, 1, 2, 4, 3, 5}).reshape({b, ns * nm, kD, kD});
  return {Epad, Sg};
}

std::pair<at::Tensor, at::Tensor> SparseStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& eta,
                                             const at::Tensor& poses, const at::Tensor& disps,
                                             const at::Tensor& intrinsics, const at::Tensor& ii, const at::Tensor& jj,
                                             const at::Tensor& ii_host, const at::Tensor& jj_host, const Options& opts,
                                             bool kernel) {
  const int64_t b = disps.size(0), h = disps.size(2), wd = disps.size(3), hw = h * wd, e = ii.size(0);
  Part part;
  part.Begin("dba::layout");
  const SparseLayout L = MakeLayout(ii_host, jj_host, disps.size(1), opts.fixedp, disps.device());
  part.Begin("dba::assembly");
  const EdgeTerms t = AssembleEdges(kernel, target, weight, poses, disps, intrinsics, ii, jj, opts, true);
  part.Begin("dba::schur");
  auto opt = disps.options();
  auto C = at::zeros({b, L.M, hw}, opt).index_add(1, L.kk, t.C) + 1e-7;
  if (eta.defined()) C = C + eta.index_select(1, L.kx).reshape({b, L.M, hw});
  auto w = at::zeros({b, L.M, hw}, opt).index_add(1, L.kk, t.w);
  auto Q = 1.0 / C;  // [B, M, hw]
  at::Tensor dz;
  at::Tensor new_poses = poses;
  if (L.P > 0) {
    auto [H, v] = PoseSystem(t, ii, jj, L.n, L.fixed);
    auto S = Damp(H, opts);
    auto y = v;
    at::Tensor Epad;
    const int64_t nm = L.nmax, ns = L.M * nm;
    if (nm > 0) {
      at::Tensor Sg;
      std::tie(Epad, Sg) = SlotCoupling(t, L, Q);
      auto Sb = at::zeros({b, L.P * L.P + 1, kD, kD}, opt).index_add(1, L.pair_idx, Sg).slice(1, 0, L.P * L.P);
      S = S - Sb.reshape({b, L.P, L.P, kD, kD}).permute({0, 1, 3, 2, 4}).reshape({b, L.P * kD, L.P * kD});
      auto EQw = at::matmul(Epad, (Q * w).unsqueeze(-1)).reshape({b, ns, kD});
      y = y - at::zeros({b, L.P + 1, kD}, opt).index_add(1, L.slot_pose, EQw).slice(1, 0, L.P).reshape({b, L.P * kD});
    }
    part.Begin("dba::solve");
    auto dx = CholeskySolve(S, y);
    part.Begin("dba::disps");
    if (nm > 0) {
      auto dxs = at::cat({dx.reshape({b, L.P, kD}), at::zeros({b, 1, kD}, opt)}, 1)
                     .index_select(1, L.slot_pose)
                     .reshape({b, L.M, 1, nm * kD});
      dz = Q * (w - at::matmul(dxs, Epad).squeeze(2));
    } else {
      dz = Q * w;
    }
    part.Begin("dba::retract");
    new_poses = RetractPoses(poses, dx, L.P);
  } else {
    dz = Q * w;
  }
  part.Begin("dba::disps");
  auto new_disps = disps.index_add(1, L.kx, dz.reshape({b, L.M, h, wd}));
  new_disps = at::where(new_disps > opts.max_disp, at::zeros_like(new_disps), new_disps).clamp_min(opts.min_disp);
  return {new_poses, new_disps};
}

// The no-grad step: the same system as SparseStep, with the scatters of the pose block, the Schur correction and the
// right-hand side into one preallocated block buffer each (index_add_ into [P * P + 1] / [P + 1] rows, the last row
// collecting the fixed poses' terms), the damping applied in place on the diagonal blocks, the pose update of the
// free frames in one host loop or CUDA kernel, and the disparity update and clamps in place. Equal to SparseStep to
// rounding: S = (H + damping) - sum_k Sg_k and y = v - sum_k EQw_k are accumulated term by term instead of as
// (H + damping) - (sum_k Sg_k).
std::pair<at::Tensor, at::Tensor> FastStep(const StepPlanData& d, const at::Tensor& target, const at::Tensor& weight,
                                           const at::Tensor& eta, const at::Tensor& poses, const at::Tensor& disps,
                                           const at::Tensor& intrinsics, const Options& opts, bool kernel);

std::pair<at::Tensor, at::Tensor> DenseReferenceStep(const at::Tensor& target, const at::Tensor& weight,
                                                     const at::Tensor& eta, const at::Tensor& poses,
                                                     const at::Tensor& disps, const at::Tensor& intrinsics,
                                                     const at::Tensor& ii, const at::Tensor& jj, const Options& opts) {
  const int64_t b = disps.size(0), h = disps.size(2), w = disps.size(3);
  System s = AssembleDense(target, weight, poses, disps, intrinsics, ii, jj, opts, /*with_depth=*/true);
  auto C = s.C + 1e-7;
  if (eta.defined()) C = C + eta.index_select(1, s.kx).reshape({b, s.M * h * w});
  auto Q = 1.0 / C;
  at::Tensor dz;
  at::Tensor new_poses = poses;
  if (s.P > 0) {
    auto EQ = s.E * Q.unsqueeze(1);
    auto S = Damp(s.H, opts) - at::matmul(EQ, s.E.transpose(1, 2));
    auto y = s.v - at::matmul(EQ, s.w.unsqueeze(-1)).squeeze(-1);
    auto dx = CholeskySolve(S, y);
    dz = Q * (s.w - at::matmul(s.E.transpose(1, 2), dx.unsqueeze(-1)).squeeze(-1));
    new_poses = RetractPoses(poses, dx, s.P);
  } else {
    dz = Q * s.w;
  }
  auto new_disps = disps.index_add(1, s.kx, dz.reshape({b, s.M, h, w}));
  new_disps = at::where(new_disps > opts.max_disp, at::zeros_like(new_disps), new_disps).clamp_min(opts.min_disp);
  return {new_poses, new_disps};
}

}  // namespace

struct StepPlanData {
  int64_t n = 0, fixedp = 0, e = 0;
  c10::Device device = c10::Device(c10::kCPU);
  EdgeIndices ix;
  SparseLayout L;  // with scatter indices; empty when e == 0
};

int64_t StepPlan::num_edges() const { return data ? data->e : 0; }

namespace {
// "cuda" (no index: the current device, as the SLAM's options name it) and "cuda:0" are the same device when the
// current device is 0; the plan stores the indexed form (MakeStepPlan), so only the tensor's side may lack one.
c10::Device IndexedDevice(const c10::Device& d) {
  if (d.is_cuda() && !d.has_index()) return c10::impl::getDeviceGuardImpl(d.type())->getDevice();
  return d;
}
bool SamePlanDevice(const c10::Device& plan, const c10::Device& t) { return plan == IndexedDevice(t); }
}  // namespace

StepPlan MakeStepPlan(const at::Tensor& ii, const at::Tensor& jj, int64_t n, int64_t fixedp,
                      const c10::Device& device_in) {
  const c10::Device device = IndexedDevice(device_in);
  TORCH_CHECK(ii.dim() == 1 && jj.dim() == 1 && ii.size(0) == jj.size(0), "DBA: ii, jj must be [E], got ",
              ii.sizes(), " and ", jj.sizes());
  D3FLOW_CHECK_OPTION(fixedp >= 0, "ba::Options", "fixedp", std::to_string(fixedp));
  auto d = std::make_shared<StepPlanData>();
  d->n = n, d->fixedp = fixedp, d->e = ii.size(0), d->device = device;
  d->ix = MakeEdgeIndices(ii, jj, n, device);
  if (d->e > 0) d->L = MakeLayout(d->ix.ii_host, d->ix.jj_host, n, fixedp, device, /*with_scatter=*/true);
  StepPlan p;
  p.data = std::move(d);
  return p;
}

std::vector<int64_t> PlanShape(const StepPlan& plan) {
  TORCH_CHECK(plan.data != nullptr, "DBA: empty StepPlan (use MakeStepPlan)");
  const StepPlanData& d = *plan.data;
  return {d.n, d.fixedp, d.e, d.L.P, d.L.fixed, d.L.M, d.L.nmax};
}

std::vector<at::Tensor> PlanIndexTensors(const StepPlan& plan) {
  TORCH_CHECK(plan.data != nullptr, "DBA: empty StepPlan (use MakeStepPlan)");
  const StepPlanData& d = *plan.data;
  if (d.e == 0) return {};
  const SparseLayout& L = d.L;
  return {d.ix.ii, d.ix.jj, L.kx, L.kk, L.ez_slot, L.slot_pose, L.pair_idx, L.hidx, L.vidx};
}

StepPlan PlanWithIndexTensors(const StepPlan& plan, const std::vector<at::Tensor>& index) {
  const std::vector<at::Tensor> own = PlanIndexTensors(plan);
  TORCH_CHECK(index.size() == own.size(), "DBA: PlanWithIndexTensors needs ", own.size(), " index tensors, got ",
              index.size());
  for (size_t k = 0; k < own.size(); ++k) {
    TORCH_CHECK(index[k].sizes() == own[k].sizes() && index[k].scalar_type() == at::kLong &&
                    index[k].device() == own[k].device(),
                "DBA: PlanWithIndexTensors: index tensor ", k, " must be int64 ", own[k].sizes(), " on ",
                own[k].device());
  }
  auto d = std::make_shared<StepPlanData>(*plan.data);
  if (!index.empty()) {
    d->ix.ii = index[0], d->ix.jj = index[1];
    d->L.kx = index[2], d->L.kk = index[3], d->L.ez_slot = index[4], d->L.slot_pose = index[5];
    d->L.pair_idx = index[6], d->L.hidx = index[7], d->L.vidx = index[8];
  }
  StepPlan p;
  p.data = std::move(d);
  return p;
}

namespace {

std::pair<at::Tensor, at::Tensor> FastStep(const StepPlanData& d, const at::Tensor& target, const at::Tensor& weight,
                                           const at::Tensor& eta, const at::Tensor& poses, const at::Tensor& disps,
                                           const at::Tensor& intrinsics, const Options& opts, bool kernel) {
  const SparseLayout& L = d.L;
  const int64_t b = disps.size(0), h = disps.size(2), wd = disps.size(3), hw = h * wd, e = d.e;
  Part part;
  part.Begin("dba::assembly");
  const EdgeTerms t = AssembleEdges(kernel, target, weight, poses, disps, intrinsics, d.ix.ii, d.ix.jj, opts, true);
  part.Begin("dba::schur");
  auto opt = disps.options();
  auto C = at::zeros({b, L.M, hw}, opt).index_add_(1, L.kk, t.C).add_(1e-7);
  if (eta.defined()) C.add_(eta.index_select(1, L.kx).view({b, L.M, hw}));
  auto w = at::zeros({b, L.M, hw}, opt).index_add_(1, L.kk, t.w);
  auto Q = at::reciprocal(C);  // = 1.0 / C
  at::Tensor dz;
  at::Tensor new_poses = poses;
  if (L.P > 0) {
    const int64_t P = L.P, nm = L.nmax, ns = L.M * nm;
    // Pose blocks of the free poses; row P * P collects the blocks that touch a fixed pose.
    auto Hb = at::zeros({b, P * P + 1, kD, kD}, opt).index_add_(1, L.hidx, t.H.reshape({b, 4 * e, kD, kD}));
    {
      // Damp: H_dd += ep + lm * H_dd on the diagonal of the diagonal blocks (a view into Hb).
      auto dg = Hb.narrow(1, 0, P * P).view({b, P, P, kD, kD}).diagonal(0, 1, 2).diagonal(0, 1, 2);  // [B, P, 6]
      dg.add_(dg * opts.lm + opts.ep);
    }
    auto vb = at::zeros({b, P + 1, kD}, opt).index_add_(1, L.vidx, t.v.reshape({b, 2 * e, kD}));
    at::Tensor Epad;
    if (nm > 0) {
      at::Tensor Sg;
      std::tie(Epad, Sg) = SlotCoupling(t, L, Q);
      Hb.index_add_(1, L.pair_idx, Sg, -1.0);
      auto EQw = at::matmul(Epad, (Q * w).unsqueeze(-1)).view({b, ns, kD});
      vb.index_add_(1, L.slot_pose, EQw, -1.0);
    }
    auto S = Hb.narrow(1, 0, P * P).view({b, P, P, kD, kD}).permute({0, 1, 3, 2, 4}).reshape({b, P * kD, P * kD});
    auto y = vb.narrow(1, 0, P).reshape({b, P * kD});
    part.Begin("dba::solve");
    auto dx = CholeskySolve(S, y);
    part.Begin("dba::disps");
    if (nm > 0) {
      auto dxs = at::constant_pad_nd(dx.view({b, P, kD}), {0, 0, 0, 1})
                     .index_select(1, L.slot_pose)
                     .view({b, L.M, 1, nm * kD});
      dz = w.sub_(at::matmul(dxs, Epad).squeeze(2)).mul_(Q);
    } else {
      dz = w.mul_(Q);
    }
    part.Begin("dba::retract");
    new_poses = poses.is_cuda() ? RetractPosesCuda(poses, dx, L.fixed) : RetractPosesHost(poses, dx, L.fixed);
  } else {
    dz = w.mul_(Q);
  }
  part.Begin("dba::disps");
  auto new_disps = disps.index_add(1, L.kx, dz.view({b, L.M, h, wd}));
  new_disps.masked_fill_(new_disps > opts.max_disp, 0.0).clamp_min_(opts.min_disp);
  return {new_poses, new_disps};
}

bool FastPathDevice(const at::Tensor& disps) { return disps.is_cpu() || (disps.is_cuda() && HaveAssemblyKernel()); }

}  // namespace

std::pair<at::Tensor, at::Tensor> DenseBAStep(const StepPlan& plan, const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses, const at::Tensor& disps,
                                              const at::Tensor& intrinsics, const Options& opts, Backend backend) {
  Part part;
  part.Begin("dba::layout");
  TORCH_CHECK(plan.data != nullptr, "DBA: empty StepPlan (use MakeStepPlan)");
  const StepPlanData& d = *plan.data;
  CheckInputs(target, weight, poses, disps, intrinsics, d.ix.ii_host, d.ix.jj_host, opts);
  TORCH_CHECK(opts.fixedp == d.fixedp, "DBA: opts.fixedp = ", opts.fixedp, " but the plan was made for ", d.fixedp);
  TORCH_CHECK(disps.size(1) == d.n && SamePlanDevice(d.device, disps.device()), "DBA: the plan was made for N = ",
              d.n, " on ", d.device, ", got N = ", disps.size(1), " on ", disps.device());
  if (eta.defined()) {
    TORCH_CHECK(eta.sizes() == disps.sizes(), "DBA: eta must be [B, N, h, w] like disps, got ", eta.sizes());
  }
  part.End();
  if (d.e == 0) return {poses, disps};
  const at::Tensor& ii = d.ix.ii;
  const at::Tensor& jj = d.ix.jj;
  if (backend == Backend::kDenseReference)
    return DenseReferenceStep(target, weight, eta, poses, disps, intrinsics, ii, jj, opts);
  const bool needs_grad = NeedsGrad({&target, &weight, &eta, &poses, &disps, &intrinsics});
  const bool kernel = UseKernel(backend, disps, needs_grad);
  if (needs_grad || !FastPathDevice(disps))
    return SparseStep(target, weight, eta, poses, disps, intrinsics, ii, jj, d.ix.ii_host, d.ix.jj_host, opts, kernel);
  if (opts.fused_step && backend == Backend::kAuto && d.L.P <= kFusedMaxFreePoses &&
      (disps.is_cpu() || HaveFusedStepKernel())) {
    part.Begin("dba::fused");
    FusedLayout fl;
    fl.n = d.n, fl.e = d.e, fl.P = d.L.P, fl.fixed = d.L.fixed, fl.M = d.L.M, fl.nmax = d.L.nmax;
    fl.ii = d.ix.ii, fl.jj = d.ix.jj, fl.kx = d.L.kx, fl.kk = d.L.kk, fl.ez_slot = d.L.ez_slot;
    fl.slot_pose = d.L.slot_pose, fl.pair_idx = d.L.pair_idx, fl.hidx = d.L.hidx, fl.vidx = d.L.vidx;
    return disps.is_cpu() ? FusedStepHost(fl, target, weight, eta, poses, disps, intrinsics, opts)
                          : FusedStepCuda(fl, target, weight, eta, poses, disps, intrinsics, opts);
  }
  return FastStep(d, target, weight, eta, poses, disps, intrinsics, opts, kernel);
}

std::pair<at::Tensor, at::Tensor> DenseBAStep(const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses,
                                              const at::Tensor& disps, const at::Tensor& intrinsics,
                                              const at::Tensor& ii_in, const at::Tensor& jj_in, const Options& opts,
                                              Backend backend) {
  if (backend != Backend::kDenseReference && FastPathDevice(disps) &&
      !NeedsGrad({&target, &weight, &eta, &poses, &disps, &intrinsics})) {
    opts.Validate();
    TORCH_CHECK(disps.dim() == 4, "DBA: disps must be [B, N, h, w], got ", disps.sizes());
    return DenseBAStep(MakeStepPlan(ii_in, jj_in, disps.size(1), opts.fixedp, disps.device()), target, weight, eta,
                       poses, disps, intrinsics, opts, backend);
  }
  Part part;
  part.Begin("dba::layout");
  CheckInputs(target, weight, poses, disps, intrinsics, ii_in, jj_in, opts);
  const EdgeIndices ix = MakeEdgeIndices(ii_in, jj_in, disps.size(1), disps.device());
  part.End();
  const at::Tensor& ii = ix.ii;
  const at::Tensor& jj = ix.jj;
  if (ii.numel() == 0) return {poses, disps};
  if (eta.defined()) {
    TORCH_CHECK(eta.sizes() == disps.sizes(), "DBA: eta must be [B, N, h, w] like disps, got ", eta.sizes());
  }
  if (backend == Backend::kDenseReference)
    return DenseReferenceStep(target, weight, eta, poses, disps, intrinsics, ii, jj, opts);
  const bool kernel = UseKernel(backend, disps, NeedsGrad({&target, &weight, &eta, &poses, &disps, &intrinsics}));
  return SparseStep(target, weight, eta, poses, disps, intrinsics, ii, jj, ix.ii_host, ix.jj_host, opts, kernel);
}

std::pair<at::Tensor, at::Tensor> DenseBAStep(const at::Tensor& target, const at::Tensor& weight,
                                              const at::Tensor& eta, const at::Tensor& poses,
                                              const at::Tensor& disps, const at::Tensor& intrinsics,
                                              const at::Tensor& ii, const at::Tensor& jj, const Options& opts) {
  return DenseBAStep(target, weight, eta, poses, disps, intrinsics, ii, jj, opts, Backend::kAuto);
}

std::pair<at::Tensor, at::Tensor> DenseBAStepReference(const at::Tensor& target, const at::Tensor& weight,
                                                       const at::Tensor& eta, const at::Tensor& poses,
                                                       const at::Tensor& disps, const at::Tensor& intrinsics,
                                                       const at::Tensor& ii, const at::Tensor& jj,
                                                       const Options& opts) {
  return DenseBAStep(target, weight, eta, poses, disps, intrinsics, ii, jj, opts, Backend::kDenseReference);
}

at::Tensor MotionOnlyBAStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii_in,
                            const at::Tensor& jj_in, const Options& opts, Backend backend) {
  CheckInputs(target, weight, poses, disps, intrinsics, ii_in, jj_in, opts);
  const EdgeIndices ix = MakeEdgeIndices(ii_in, jj_in, disps.size(1), disps.device());
  const at::Tensor& ii = ix.ii;
  const at::Tensor& jj = ix.jj;
  if (ii.numel() == 0) return poses;
  if (backend == Backend::kDenseReference) {
    System s = AssembleDense(target, weight, poses, disps, intrinsics, ii, jj, opts, /*with_depth=*/false);
    if (s.P == 0) return poses;
    return RetractPoses(poses, CholeskySolve(Damp(s.H, opts), s.v), s.P);
  }
  const int64_t n = disps.size(1), P = n - std::min<int64_t>(opts.fixedp, n);
  if (P == 0) return poses;
  const bool kernel = UseKernel(backend, disps, NeedsGrad({&target, &weight, &poses, &disps, &intrinsics}));
  auto t = AssembleEdges(kernel, target, weight, poses, disps, intrinsics, ii, jj, opts, /*with_depth=*/false);
  auto [H, v] = PoseSystem(t, ii, jj, n, n - P);
  return RetractPoses(poses, CholeskySolve(Damp(H, opts), v), P);
}

at::Tensor MotionOnlyBAStep(const at::Tensor& target, const at::Tensor& weight, const at::Tensor& poses,
                            const at::Tensor& disps, const at::Tensor& intrinsics, const at::Tensor& ii,
                            const at::Tensor& jj, const Options& opts) {
  return MotionOnlyBAStep(target, weight, poses, disps, intrinsics, ii, jj, opts, Backend::kAuto);
}

}  // namespace ba
}  // namespace d3flow
