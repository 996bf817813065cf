// SequenceGtSource: rigid GT reprojection for static pixels, chained GT flow for dynamic ones.
#include "evaluator/oracle_source.h"

#include <cmath>
#include <limits>
#include <vector>

#include <torch/torch.h>

#include "common/error.h"

namespace d3flow {
namespace eval {

namespace {
double Bilinear(const data::ImageF32& im, double u, double v, int c) {
  const int x0 = int(std::floor(u)), y0 = int(std::floor(v));
  const double ax = u - x0, ay = v - y0;
  double acc = 0, wsum = 0;
  for (int dy = 0; dy <= 1; ++dy)
    for (int dx = 0; dx <= 1; ++dx) {
      const int x = x0 + dx, y = y0 + dy;
      if (x < 0 || y < 0 || x >= im.width || y >= im.height) continue;
      const double wgt = (dx ? ax : 1 - ax) * (dy ? ay : 1 - ay);
      acc += wgt * im.at(y, x, c);
      wsum += wgt;
    }
  return wsum > 0 ? acc / wsum : 0.0;
}
}  // namespace

SequenceGtSource::SequenceGtSource(const data::Sequence& seq, int64_t work_h, int64_t work_w, int cache_frames)
    : seq_(seq), cache_frames_(std::max(4, cache_frames)) {
  if (!seq_.has_depth() || !seq_.has_gt_poses())
    throw InvalidArgument("sequence " + seq_.name +
                          ": the oracle needs ground-truth depth and poses (Sequence::load_depth, gt_poses)");
  sx_ = double(work_w) / seq_.width;
  sy_ = double(work_h) / seq_.height;
}

const SequenceGtSource::FrameGt& SequenceGtSource::Get(int64_t i) {
  auto it = cache_.find(i);
  if (it != cache_.end()) return it->second;
  FrameGt g;
  g.depth = seq_.Depth(int(i));
  if (seq_.has_dynamic_mask()) g.mask = seq_.DynamicMask(int(i));
  if (seq_.has_flow() && i + 1 < seq_.num_frames) g.flow = seq_.Flow(int(i));
  if (int(cache_.size()) >= cache_frames_) {
    cache_.erase(lru_.front());
    lru_.pop_front();
  }
  lru_.push_back(i);
  return cache_.emplace(i, std::move(g)).first->second;
}

bool SequenceGtSource::Chain(int64_t a, int64_t b, double* u, double* v) {
  for (int64_t t = a; t < b; ++t) {
    const FrameGt& g = Get(t);
    if (g.flow.empty()) return false;
    if (*u < -0.5 || *v < -0.5 || *u > seq_.width - 0.5 || *v > seq_.height - 0.5) return false;
    const double du = Bilinear(g.flow, *u, *v, 0), dv = Bilinear(g.flow, *u, *v, 1);
    *u += du;
    *v += dv;
  }
  return *u >= -0.5 && *v >= -0.5 && *u <= seq_.width - 0.5 && *v <= seq_.height - 0.5;
}

at::Tensor SequenceGtSource::DynamicMask(int64_t i, int64_t h, int64_t w) {
  auto out = at::ones({h, w});
  if (!seq_.has_dynamic_mask()) return out;
  const FrameGt& g = Get(i);
  auto a = out.accessor<float, 2>();
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x) {
      const int u = std::min(seq_.width - 1, int(std::lround(8.0 * x / sx_)));
      const int v = std::min(seq_.height - 1, int(std::lround(8.0 * y / sy_)));
      a[y][x] = g.mask.at(v, u) ? 1.f : 0.f;
    }
  return out;
}

at::Tensor SequenceGtSource::Correspondences(int64_t i, int64_t j, bool right, int64_t h, int64_t w) {
  auto out = at::zeros({h, w, 3});
  auto a = out.accessor<float, 3>();
  const FrameGt gi = Get(i);  // copy: Get(j) below may evict
  const data::Intrinsics Ki = seq_.intrinsics[size_t(i)], Kj = seq_.intrinsics[size_t(j)];
  const Eigen::Isometry3d Ti = geo::PoseFromVec7(seq_.gt_poses[size_t(i)]);
  const Eigen::Isometry3d Tj = geo::PoseFromVec7(seq_.gt_poses[size_t(j)]);
  const Eigen::Isometry3d Tji = Tj * Ti.inverse();
  // Dynamic pixels of backward edges: splat the chained flow j -> i into frame i (front-most by depth).
  std::vector<float> splat_u, splat_v, splat_z;
  bool need_splat = false;
  if (!right && j < i && !gi.mask.empty() && seq_.has_flow()) {
    for (int64_t y = 0; y < h && !need_splat; ++y)
      for (int64_t x = 0; x < w; ++x) {
        const int u = std::min(seq_.width - 1, int(std::lround(8.0 * x / sx_)));
        const int v = std::min(seq_.height - 1, int(std::lround(8.0 * y / sy_)));
        if (!gi.mask.at(v, u)) {
          need_splat = true;
          break;
        }
      }
  }
  if (need_splat) {
    const int W = seq_.width, H = seq_.height;
    splat_u.assign(size_t(W) * H, std::numeric_limits<float>::quiet_NaN());
    splat_v = splat_u;
    splat_z.assign(size_t(W) * H, std::numeric_limits<float>::infinity());
    const data::ImageF32 dj = Get(j).depth;
    const data::ImageU8 mj = Get(j).mask;
    for (int q = 0; q < H; ++q)
      for (int p = 0; p < W; ++p) {
        if (!mj.empty() && mj.at(q, p)) continue;  // only moving surfaces are needed
        double u = p, v = q;
        if (!Chain(j, i, &u, &v)) continue;
        const int ru = int(std::lround(u)), rv = int(std::lround(v));
        if (ru < 0 || rv < 0 || ru >= W || rv >= H) continue;
        const float z = dj.at(q, p);
        const size_t k = size_t(rv) * W + ru;
        if (z < splat_z[k]) {
          splat_z[k] = z;
          splat_u[k] = float(p + (ru - u));
          splat_v[k] = float(q + (rv - v));
        }
      }
  }
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x) {
      const int u = std::min(seq_.width - 1, int(std::lround(8.0 * x / sx_)));
      const int v = std::min(seq_.height - 1, int(std::lround(8.0 * y / sy_)));
      const double z = gi.depth.at(v, u);
      if (!(z > 0) || !std::isfinite(z)) continue;
      double tu = 0, tv = 0;
      bool ok = false;
      if (right) {
        tu = u - Ki.fx * seq_.baseline / z;
        tv = v;
        ok = seq_.baseline > 0;
      } else if (!gi.mask.empty() && !gi.mask.at(v, u) && seq_.has_flow()) {
        if (j > i) {
          tu = u;
          tv = v;
          ok = Chain(i, j, &tu, &tv);
        } else if (need_splat) {
          const size_t k = size_t(v) * seq_.width + u;
          ok = std::isfinite(splat_u[k]);
          tu = splat_u[k];
          tv = splat_v[k];
        }
      } else {
        const Eigen::Vector3d Xc(z * (u - Ki.cx) / Ki.fx, z * (v - Ki.cy) / Ki.fy, z);
        const Eigen::Vector3d Xj = Tji * Xc;
        if (Xj.z() > 1e-6) {
          tu = Kj.fx * Xj.x() / Xj.z() + Kj.cx;
          tv = Kj.fy * Xj.y() / Xj.z() + Kj.cy;
          ok = true;
        }
      }
      if (!ok || !std::isfinite(tu) || !std::isfinite(tv)) continue;
      // Out of view in the target image: no correspondence (as Chain for dynamic pixels). A flow network cannot
      // match such pixels either, and their exact targets (far outside the image for points that come close to
      // the camera under forward motion) dominate -- and derail -- the first DBA steps of a new long edge.
      if (tu < -0.5 || tv < -0.5 || tu > seq_.width - 0.5 || tv > seq_.height - 0.5) continue;
      a[y][x][0] = float(tu * sx_ / 8.0);
      a[y][x][1] = float(tv * sy_ / 8.0);
      a[y][x][2] = 1.f;
    }
  return out;
}

}  // namespace eval
}  // namespace d3flow
