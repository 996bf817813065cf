// The fused induced-coordinates kernel's arguments from tensors, shared by the CUDA wrapper
// (cuda/induced_coords_cuda.cc) and the host emulation (induced_coords.cc): one place that maps the layouts.
#pragma once

#include <ATen/ATen.h>

#include "core/ba/cuda/induced_coords.cuh"
#include "core/ba/induced_coords.h"

namespace d3flow {
namespace ba {
namespace detail {

// ps [N, 7], ds [N, H, W], ks [N, 4] of dtype T and iic / jjc [E] int64, all contiguous; coords [E, H, W, 2] and
// vd [E, H, W] the outputs (fresh, contiguous).
template <typename T>
cuda::InducedArgs<T> MakeInducedArgs(const at::Tensor& ps, const at::Tensor& ds, const at::Tensor& ks,
                                     const at::Tensor& iic, const at::Tensor& jjc, const InducedOptions& opts,
                                     at::Tensor& coords, at::Tensor& vd) {
  cuda::InducedArgs<T> a;
  a.poses = ps.data_ptr<T>();
  a.disps = ds.data_ptr<T>();
  a.intrinsics = ks.data_ptr<T>();
  a.ii = iic.data_ptr<int64_t>();
  a.jj = jjc.data_ptr<int64_t>();
  a.n = ds.size(0), a.e = iic.size(0), a.ht = ds.size(1), a.wd = ds.size(2);
  a.stereo_self_edges = opts.stereo_self_edges;
  a.stereo_tx = static_cast<T>(opts.stereo_tx);
  a.translation_only = opts.translation_only;
  a.coords = coords.data_ptr<T>();
  a.valid = vd.data_ptr<T>();
  return a;
}

}  // namespace detail
}  // namespace ba
}  // namespace d3flow
