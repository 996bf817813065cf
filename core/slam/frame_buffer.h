// The SLAM's frame buffer (DROID's DepthVideo): a fixed number of keyframe slots, preallocated once, so memory is
// bounded however long the sequence is; features live on the compute device (half precision on CUDA).
//
// Slots 0..size()-1 hold keyframes in time order. Removing a slot shifts the later ones down (DROID's
// rm_keyframe); the SLAM evicts the oldest keyframes to a small CPU archive when the buffer is full.
// Extra slots beyond max_keyframes (`reserve`) hold the trajectory filler's temporary frames.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>
#include <c10/core/TensorOptions.h>

namespace d3flow {
namespace slam {

class FrameBuffer {
 public:
  // capacity: slots (> 0); ht, wd: the 1/8-resolution grid; opts: float32 on the compute device;
  // feature_dtype: storage type of operator features (at::kHalf on CUDA saves half the memory).
  FrameBuffer(int64_t capacity, int64_t ht, int64_t wd, const c10::TensorOptions& opts, at::ScalarType feature_dtype);

  int64_t size() const { return size_; }
  int64_t capacity() const { return capacity_; }
  int64_t ht() const { return ht_; }
  int64_t wd() const { return wd_; }
  const c10::TensorOptions& options() const { return opts_; }
  at::ScalarType feature_dtype() const { return feature_dtype_; }

  // Appends a slot (throws std::runtime_error when full); returns its index. Pose = identity, disps = 1,
  // no depth prior, mask = 1, depth_info = +inf until set.
  int64_t Append(int64_t frame_index, double timestamp);
  // Removes slot k, shifting k+1.. down by one (all tensors and features).
  void Remove(int64_t k);
  // Drops slots >= n.
  void Truncate(int64_t n);

  // Per-slot data (first dimension = capacity; only [0, size()) is meaningful).
  at::Tensor poses;       // [C, 7] float32 SE3 T_cw (world -> camera), scene units
  at::Tensor disps;       // [C, h, w] inverse depth (1 / scene units)
  at::Tensor disps_sens;  // [C, h, w] sensor inverse depth prior (RGB-D), 0 = none
  at::Tensor intrinsics;  // [C, 4] fx fy cx cy at 1/8 resolution
  at::Tensor masks;       // [C, h, w] dynamic mask M_d (1 = static) last estimated for the slot's pixels
  at::Tensor colors;      // [C, 3, h, w] uint8 RGB at 1/8 resolution (point-cloud colours)
  // [C, h, w] how well the slot's inverse depths are constrained: per pixel, the sum over the edges of the latest
  // DBA that updated the slot's depths (the slot a source there) of the pixel's mean (x, y) weight, plus 1 where an
  // RGB-D prior holds it; +inf until such a DBA has run (unknown = trusted). Written by FactorGraph's BA, read by
  // the trajectory filler (SlamOptions::filler_info_thresh).
  at::Tensor depth_info;
  std::vector<int64_t> frame_index;  // [C] sequence frame number
  std::vector<double> timestamp;     // [C] seconds

  // Operator features by name: [C, per_slot...] of feature_dtype on the device, allocated on first use.
  at::Tensor& Feature(const std::string& name, at::IntArrayRef per_slot_shape);
  bool HasFeature(const std::string& name) const { return features_.count(name) > 0; }
  const at::Tensor& Feature(const std::string& name) const;  // throws std::out_of_range when absent

  // Bytes held by all tensors of the buffer.
  int64_t MemoryBytes() const;

 private:
  int64_t capacity_, ht_, wd_;
  c10::TensorOptions opts_;
  at::ScalarType feature_dtype_;
  int64_t size_ = 0;
  std::map<std::string, at::Tensor> features_;
};

}  // namespace slam
}  // namespace d3flow
