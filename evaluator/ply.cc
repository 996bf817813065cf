// WritePointCloudPly: back-projects every kept keyframe pixel into the world and writes binary PLY.
#include "evaluator/ply.h"

#include <cstring>
#include <fstream>
#include <vector>

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/pose.h"

namespace d3flow {
namespace eval {

int64_t WritePointCloudPly(const std::string& path, const slam::SlamResult& r, const PointCloudOptions& o) {
  struct P {
    float x, y, z;
    uint8_t c[3];
  };
  std::vector<P> pts;
  for (const auto& k : r.keyframes) {
    if (!k.disps.defined()) continue;
    const Eigen::Isometry3d Twc =
        geo::PoseFromVec7({k.pose_cw[0], k.pose_cw[1], k.pose_cw[2], k.pose_cw[3], k.pose_cw[4], k.pose_cw[5],
                            k.pose_cw[6]}).inverse();
    auto d = k.disps.contiguous();
    auto m = k.mask.defined() ? k.mask.contiguous() : at::ones_like(d);
    auto c = k.color.defined() ? k.color.contiguous() : at::full({3, d.size(0), d.size(1)}, 200, at::kByte);
    const int64_t h = d.size(0), w = d.size(1);
    const float* dp = d.data_ptr<float>();
    const float* mp = m.data_ptr<float>();
    const uint8_t* cp = c.data_ptr<uint8_t>();
    for (int64_t y = 0; y < h; ++y)
      for (int64_t x = 0; x < w; ++x) {
        const float di = dp[y * w + x];
        if (!(di > o.min_disp) || (o.static_only && mp[y * w + x] < 0.5f)) continue;
        const Eigen::Vector3d Xc((x - k.intrinsics[2]) / k.intrinsics[0] / di,
                                 (y - k.intrinsics[3]) / k.intrinsics[1] / di, 1.0 / di);
        const Eigen::Vector3d Xw = Twc * Xc;
        P p{float(Xw.x()), float(Xw.y()), float(Xw.z()), {cp[y * w + x], cp[h * w + y * w + x], cp[2 * h * w + y * w + x]}};
        pts.push_back(p);
      }
  }
  std::ofstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open for writing");
  f << "ply\nformat binary_little_endian 1.0\ncomment d3flow SLAM point cloud (world frame = first keyframe)\n"
    << "element vertex " << pts.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  for (const auto& p : pts) {
    f.write(reinterpret_cast<const char*>(&p.x), 12);
    f.write(reinterpret_cast<const char*>(p.c), 3);
  }
  if (!f) throw IoError(path, "write failed");
  return int64_t(pts.size());
}

}  // namespace eval
}  // namespace d3flow
