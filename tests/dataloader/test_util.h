// Shared helpers of the dataloader tests: scratch folders, bilinear sampling, photometric warp errors.
#pragma once

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>

#include <Eigen/Geometry>

#include "dataloader/image.h"
#include "core/geometry/pose.h"
#include "dataloader/sequence.h"

#include "common/dir.h"

namespace d3flow {
namespace data {
namespace testing {

// A fresh scratch folder under the system temp dir, removed at scope exit.
struct ScratchDir {
  std::string path;
  explicit ScratchDir(const std::string& tag) {
    path = (std::filesystem::temp_directory_path() / ("d3flow_" + tag + "_" + std::to_string(::getpid()))).string();
    RemoveAll(path);
    std::filesystem::create_directories(path);
  }
  ~ScratchDir() {
    try {
      RemoveAll(path);
    } catch (const std::exception&) {  // a destructor must not throw; a leftover scratch folder is harmless
    }
  }
};

inline double SampleGray(const ImageU8& im, double x, double y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const double ax = x - x0, ay = y - y0;
  auto g = [&](int xx, int yy) {
    const uint8_t* p = &im.at(yy, xx, 0);
    return (double(p[0]) + p[1] + p[2]) / 3.0;
  };
  return (1 - ay) * ((1 - ax) * g(x0, y0) + ax * g(x0 + 1, y0)) + ay * ((1 - ax) * g(x0, y0 + 1) + ax * g(x0 + 1, y0 + 1));
}

struct WarpErrors {
  double warp = 0, identity = 0;
  int64_t pixels = 0;
};

// Mean |I_i(p) - I_j(w(p))| over static pixels of frame i with valid depth whose warp lands inside frame j,
// w from depth_i, K and T_cw poses; and the identity warp |I_i(p) - I_j(p)| over the same pixels.
inline WarpErrors PhotometricWarp(const Sequence& s, int i, int j) {
  const ImageU8 Ii = s.Left(i), Ij = s.Left(j);
  const ImageF32 D = s.Depth(i);
  const ImageU8 M = s.has_dynamic_mask() ? s.DynamicMask(i) : ImageU8(Ii.width, Ii.height, 1, 1);
  const Intrinsics& Ki = s.intrinsics[size_t(i)];
  const Intrinsics& Kj = s.intrinsics[size_t(j)];
  const Eigen::Isometry3d T_ji = geo::PoseFromVec7(s.gt_poses[size_t(j)]) * geo::PoseFromVec7(s.gt_poses[size_t(i)]).inverse();
  WarpErrors e;
  for (int y = 0; y < Ii.height; ++y)
    for (int x = 0; x < Ii.width; ++x) {
      const double d = D.at(y, x);
      if (!(d > 0) || !M.at(y, x)) continue;
      const Eigen::Vector3d X = T_ji * Eigen::Vector3d((x - Ki.cx) / Ki.fx * d, (y - Ki.cy) / Ki.fy * d, d);
      if (X.z() <= 1e-6) continue;
      const double u = Kj.fx * X.x() / X.z() + Kj.cx, v = Kj.fy * X.y() / X.z() + Kj.cy;
      if (u < 0 || v < 0 || u > Ii.width - 2 || v > Ii.height - 2) continue;
      e.warp += std::abs(SampleGray(Ii, x, y) - SampleGray(Ij, u, v));
      e.identity += std::abs(SampleGray(Ii, x, y) - SampleGray(Ij, x, y));
      ++e.pixels;
    }
  if (e.pixels) {
    e.warp /= double(e.pixels);
    e.identity /= double(e.pixels);
  }
  return e;
}

}  // namespace testing
}  // namespace data
}  // namespace d3flow
