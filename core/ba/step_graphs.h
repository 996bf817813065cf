// CUDA graphs of the DBA steps of one SLAM bundle adjustment (issue 18). slam::FactorGraph::Ba runs `steps`
// no-grad DBA steps over one plan (ba::DenseBAStep(plan, ...), the fast step: the assembly kernel, ~450 small ATen
// ops, the pose-update kernel) and re-ties its virtual frames after each. At 240x320 on an H100 those steps take
// 2.8 ms per call for ~450 ATen ops and no host synchronisation: bound by the host's kernel launches, not by the
// GPU. A graph captures the whole loop of one call once per SHAPE and replays all its kernels with one launch.
//
// Per call: the inputs (target, weight, eta, poses, disps, intrinsics, the tie's index and x translation) and the
// plan's device index tensors (ba::PlanIndexTensors: the plan is rebuilt every frame, its values change, its sizes
// repeat) are copied into the graph's static buffers, the graph is replayed on the current stream, and CLONES of
// its final poses and disps are returned. The key holds every size the captured kernels were launched with (b, n,
// h, w, dtype, device, the plan's shape {n, fixedp, e, P, fixed, M, nmax}, steps, nv, eta present) and every
// ba::Options value that ATen bakes into the captured kernels as a scalar argument (lm, ep, weight_scale,
// min_disp, max_disp; bit patterns) and fused_step (another implementation), so that a replay runs exactly the
// kernels an eager run of that call would.
// A new key is run eagerly once on a side stream (warm-up: cuBLAS / cuSOLVER handles and workspaces, the lazy
// linalg library, the allocator's blocks), then captured there; capture fences with host synchronisations, a
// replay adds none.
//
// Eager (RunEager: exactly FactorGraph's loop) instead of a graph: CPU tensors, grad mode on, a build without CUDA
// (HaveStepGraphs()), no edges or more than max_edges edges (the backend's global BA), steps < 1, mixed dtypes /
// devices, a new key once max_graphs graphs exist (no eviction: a recapture costs a warm-up, a capture and host
// syncs, more than the eager call it would save, so a shape stream that does not repeat is better left eager; the
// stats tell), and after any capture failure: the capture is ended, the cache disables itself (disabled(), logged
// once) and every later call runs eagerly -- a capture failure never stops a SLAM run (the failed capture's
// CUDAGraph and its pool blocks are leaked on purpose, once: cuda/step_graphs_cuda.cc says why). Motion-only BAs
// (the trajectory filler) never come here.
//
// Capturability of the path (what the capture relies on; a violation is a capture error, hence eager): the assembly
// kernel (AssembleEdgesCuda) and the pose-update kernel (RetractPosesCuda) launch on
// c10::cuda::getCurrentCUDAStream(), never on the legacy default stream; the solve (CholeskySolve:
// at::linalg_cholesky_ex with check_errors = false + two linalg_solve_triangular, batch 1) reads no flag back to the
// host -- cuSOLVER's potrf for one matrix and cuBLAS' trsm are capturable; ATen may pick MAGMA for batched
// factorisations, which might not be (this cache sees batch 1 only from the SLAM, and the fallback covers it).
//
// The graphs' intermediates live in one memory pool shared by the cache's graphs (as net::UpdateGraphCache): a
// graph reads only its own static buffers (allocated outside the pool), its outputs stay referenced by the cache,
// and every call copies in, replays and clones out on one stream, so no two replays overlap.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>

#include <ATen/core/Tensor.h>

#include "core/ba/dba.h"

namespace d3flow {
namespace ba {

struct StepGraphOptions {
  int64_t max_graphs = 64;  // at most this many captured keys; new keys beyond run eagerly (>= 0)
  int64_t max_edges = 256;  // calls with more edges run eagerly (>= 1)
};

struct StepGraphStats {
  int64_t graphs = 0;    // captured keys (graphs alive)
  int64_t replays = 0;   // calls answered by a graph (including each capture's first replay)
  int64_t eager = 0;     // calls run eagerly (not eligible, the cache full, disabled)
  int64_t failures = 0;  // captures that failed (the cache then disables itself: 0 or 1)
};

// The virtual frames' re-tie after every step (slam::FactorGraph's stereo / RGB-D virtual frames, b = 1): frames
// 0..nv-1 of poses[0] become poses[0][nv + index[k]] with tx[k] added to the x translation. Undefined index: no
// virtual frames (nv = 0).
struct VirtualTie {
  at::Tensor index;  // [nv] int64 on the data's device
  at::Tensor tx;     // [nv] poses' dtype and device
  int64_t nv() const { return index.defined() ? index.numel() : 0; }
};

class StepGraphCache {
 public:
  // Throws InvalidArgument naming StepGraphOptions::<field> for out-of-range options.
  explicit StepGraphCache(StepGraphOptions opts = {});
  ~StepGraphCache();
  StepGraphCache(const StepGraphCache&) = delete;
  StepGraphCache& operator=(const StepGraphCache&) = delete;

  // `steps` times: (poses, disps) = DenseBAStep(plan, target, weight, eta, poses, disps, intrinsics, opts), then the
  // re-tie (tie.nv() > 0); returns the final (poses, disps). Through the key's graph when eligible (above; the
  // returned tensors are then fresh clones), else RunEager. Inputs as DenseBAStep's.
  std::pair<at::Tensor, at::Tensor> Run(const StepPlan& plan, const at::Tensor& target, const at::Tensor& weight,
                                        const at::Tensor& eta, const at::Tensor& poses, const at::Tensor& disps,
                                        const at::Tensor& intrinsics, const Options& opts, int64_t steps,
                                        const VirtualTie& tie = {});
  StepGraphStats stats() const;
  const StepGraphOptions& options() const { return opts_; }
  bool disabled() const { return disabled_; }
  // Drops every graph and its memory (the next call of each key captures again); a disabled cache stays disabled.
  void Clear();

  // Why a call would not be eligible for a graph ("" when it is), before the cache-full check: "cpu", "grad mode",
  // "no cuda build", "steps", "edges", "dtype/device", "disabled". For the stats and the tests.
  std::string EagerReason(const StepPlan& plan, const at::Tensor& target, const at::Tensor& weight,
                          const at::Tensor& eta, const at::Tensor& poses, const at::Tensor& disps,
                          const at::Tensor& intrinsics, int64_t steps, const VirtualTie& tie) const;

 private:
  struct Impl;
  StepGraphOptions opts_;
  std::unique_ptr<Impl> impl_;  // the graphs (CUDA builds only)
  int64_t eager_ = 0;
  bool disabled_ = false;
};

// The eager loop (FactorGraph::Ba's, op for op): `steps` DenseBAStep calls, each followed by the re-tie, which
// writes into the step's output poses in place (into `poses` itself when a step leaves the poses unchanged: P == 0).
std::pair<at::Tensor, at::Tensor> RunStepsEager(const StepPlan& plan, const at::Tensor& target,
                                                const at::Tensor& weight, const at::Tensor& eta, at::Tensor poses,
                                                at::Tensor disps, const at::Tensor& intrinsics, const Options& opts,
                                                int64_t steps, const VirtualTie& tie);

// True when this build can capture graphs (D3FLOW_WITH_CUDA); otherwise StepGraphCache always runs eagerly.
bool HaveStepGraphs();

}  // namespace ba
}  // namespace d3flow
