// FrameBuffer: preallocated keyframe slots with shifting removal.
#include "core/slam/frame_buffer.h"

#include <limits>
#include <stdexcept>

#include <torch/torch.h>

namespace d3flow {
namespace slam {

FrameBuffer::FrameBuffer(int64_t capacity, int64_t ht, int64_t wd, const c10::TensorOptions& opts,
                         at::ScalarType feature_dtype)
    : capacity_(capacity), ht_(ht), wd_(wd), opts_(opts.dtype(at::kFloat)), feature_dtype_(feature_dtype) {
  TORCH_CHECK(capacity > 0 && ht > 0 && wd > 0, "FrameBuffer: bad sizes ", capacity, " ", ht, " ", wd);
  poses = at::zeros({capacity, 7}, opts_);
  poses.select(1, 6).fill_(1.0);
  disps = at::ones({capacity, ht, wd}, opts_);
  disps_sens = at::zeros({capacity, ht, wd}, opts_);
  intrinsics = at::zeros({capacity, 4}, opts_);
  masks = at::ones({capacity, ht, wd}, opts_);
  colors = at::zeros({capacity, 3, ht, wd}, opts_.dtype(at::kByte));
  depth_info = at::full({capacity, ht, wd}, std::numeric_limits<float>::infinity(), opts_);
  frame_index.assign(size_t(capacity), -1);
  timestamp.assign(size_t(capacity), 0.0);
}

int64_t FrameBuffer::Append(int64_t index, double t) {
  if (size_ >= capacity_) throw std::runtime_error("FrameBuffer: full (" + std::to_string(capacity_) + " slots)");
  const int64_t k = size_++;
  poses[k].zero_();
  poses[k][6] = 1.0;
  disps[k].fill_(1.0);
  disps_sens[k].zero_();
  masks[k].fill_(1.0);
  depth_info[k].fill_(std::numeric_limits<float>::infinity());
  frame_index[size_t(k)] = index;
  timestamp[size_t(k)] = t;
  return k;
}

void FrameBuffer::Remove(int64_t k) {
  TORCH_CHECK(k >= 0 && k < size_, "FrameBuffer::Remove: slot ", k, " out of [0, ", size_, ")");
  auto shift = [&](at::Tensor& t) {
    if (k + 1 < size_) t.slice(0, k, size_ - 1).copy_(t.slice(0, k + 1, size_).clone());
  };
  shift(poses);
  shift(disps);
  shift(disps_sens);
  shift(intrinsics);
  shift(masks);
  shift(colors);
  shift(depth_info);
  for (auto& f : features_) shift(f.second);
  frame_index.erase(frame_index.begin() + k);
  frame_index.push_back(-1);
  timestamp.erase(timestamp.begin() + k);
  timestamp.push_back(0.0);
  --size_;
}

void FrameBuffer::Truncate(int64_t n) {
  TORCH_CHECK(n >= 0 && n <= size_, "FrameBuffer::Truncate: ", n, " > size ", size_);
  size_ = n;
}

at::Tensor& FrameBuffer::Feature(const std::string& name, at::IntArrayRef per_slot_shape) {
  auto it = features_.find(name);
  if (it == features_.end()) {
    std::vector<int64_t> shape{capacity_};
    shape.insert(shape.end(), per_slot_shape.begin(), per_slot_shape.end());
    it = features_.emplace(name, at::zeros(shape, opts_.dtype(feature_dtype_))).first;
  }
  return it->second;
}

const at::Tensor& FrameBuffer::Feature(const std::string& name) const { return features_.at(name); }

int64_t FrameBuffer::MemoryBytes() const {
  int64_t b = 0;
  for (const at::Tensor* t : {&poses, &disps, &disps_sens, &intrinsics, &masks, &colors, &depth_info}) b += t->nbytes();
  for (const auto& f : features_) b += f.second.nbytes();
  return b;
}

}  // namespace slam
}  // namespace d3flow
