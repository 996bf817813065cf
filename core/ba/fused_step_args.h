// The kernel arguments of one fused DBA step from its tensors (shared by the host loops, fused_step.cc, and the CUDA
// wrapper, cuda/ba_fused_cuda.cc, so both fill them identically). Internal to core/ba.
#pragma once

#include <ATen/core/Tensor.h>

#include "core/ba/cuda/ba_assembly_args.h"
#include "core/ba/cuda/ba_fused_terms.cuh"
#include "core/ba/fused_step.h"

namespace d3flow {
namespace ba {
namespace detail {

// The contiguous inputs, the workspace buffer and the output disparities of one step.
struct FusedTensors {
  at::Tensor target, weight, eta, poses, disps, intrinsics;  // contiguous; eta may be undefined
  at::Tensor ws;                                              // [FusedWorkspace::total]
  at::Tensor out_disps;                                       // [B, N, h, w]
};

template <typename T>
void FillFusedArgs(const FusedLayout& L, const FusedTensors& t, const FusedWorkspace& W, const Options& opts,
                   cuda::AssemblyArgs<T>* as, cuda::FusedArgs<T>* a) {
  const int64_t b = t.disps.size(0), h = t.disps.size(2), wd = t.disps.size(3);
  T* ws = t.ws.data_ptr<T>();
  as->target = t.target.data_ptr<T>();
  as->weight = t.weight.data_ptr<T>();
  as->poses = t.poses.data_ptr<T>();
  as->disps = t.disps.data_ptr<T>();
  as->intrinsics = t.intrinsics.data_ptr<T>();
  as->ii = L.ii.data_ptr<int64_t>();
  as->jj = L.jj.data_ptr<int64_t>();
  as->batch = b, as->n = L.n, as->e = L.e, as->ht = h, as->wd = wd;
  as->weight_scale = static_cast<T>(opts.weight_scale);
  as->with_depth = true;
  as->H = ws + W.H, as->v = ws + W.v, as->Ez = ws + W.Ez, as->C = ws + W.C, as->w = ws + W.w;

  a->batch = b, a->n = L.n, a->e = L.e, a->hw = h * wd;
  a->P = L.P, a->fixed = L.fixed, a->M = L.M, a->nmax = L.nmax;
  a->lm = static_cast<T>(opts.lm), a->ep = static_cast<T>(opts.ep);
  a->min_disp = static_cast<T>(opts.min_disp), a->max_disp = static_cast<T>(opts.max_disp);
  a->kx = L.kx.data_ptr<int64_t>(), a->kk = L.kk.data_ptr<int64_t>(), a->ez_slot = L.ez_slot.data_ptr<int64_t>();
  a->slot_pose = L.slot_pose.data_ptr<int64_t>(), a->pair_idx = L.pair_idx.data_ptr<int64_t>();
  a->hidx = L.hidx.data_ptr<int64_t>(), a->vidx = L.vidx.data_ptr<int64_t>();
  a->H = as->H, a->v = as->v, a->Ez = as->Ez, a->C = as->C, a->w = as->w;
  a->eta = t.eta.defined() ? t.eta.data_ptr<T>() : nullptr;
  a->disps = as->disps;
  a->Q = ws + W.Q, a->wm = ws + W.wm, a->Epad = ws + W.Epad, a->Sg = ws + W.Sg, a->EQw = ws + W.EQw;
  a->S = ws + W.S, a->y = ws + W.y, a->ok = reinterpret_cast<int*>(ws + W.ok), a->dx = ws + W.dx;
  a->link_head = reinterpret_cast<int*>(ws + W.link_head), a->link_next = reinterpret_cast<int*>(ws + W.link_next);
  a->col = ws + W.col, a->z = ws + W.z;
  a->out_disps = t.out_disps.data_ptr<T>();
}

}  // namespace detail
}  // namespace ba
}  // namespace d3flow
