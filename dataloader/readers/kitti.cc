// KITTI odometry reader: calib.txt projections, times, poses of cam0 -> the chosen camera (readers.h).
#include "dataloader/readers.h"

#include <filesystem>
#include <map>

#include <Eigen/LU>
#include <Eigen/SVD>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

void KittiOptions::Validate() const {}

Sequence ReadKitti(const std::string& dir_in, const std::string& name, const KittiOptions& o) {
  o.Validate();
  const std::string dir = Normal(dir_in);
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string calib = dir + "/calib.txt", times = dir + "/times.txt";
  if (!IsFile(calib)) throw IoError(calib, "missing (not a KITTI odometry sequence folder)");
  std::map<std::string, Eigen::Matrix<double, 3, 4>> P;
  int n = 0;
  for (const auto& l : ReadLines(calib)) {
    ++n;
    if (Blank(l)) continue;
    const size_t colon = l.find(':');
    if (colon == std::string::npos) throw InvalidArgument(Where(calib, n) + "expected 'KEY: 12 numbers'");
    const std::string key = l.substr(0, colon);
    const auto c = Split(l.substr(colon + 1), false);
    if (c.size() != 12) throw InvalidArgument(Where(calib, n) + key + ": expected 12 numbers, got " + std::to_string(c.size()));
    Eigen::Matrix<double, 3, 4> M;
    for (int k = 0; k < 12; ++k) M(k / 4, k % 4) = ToDouble(c[size_t(k)], Where(calib, n));
    P[key] = M;
  }
  const std::string kl = o.color ? "P2" : "P0", kr = o.color ? "P3" : "P1";
  for (const auto& k : {kl, kr})
    if (!P.count(k)) throw InvalidArgument(calib + ": " + k + " missing");
  const Eigen::Matrix<double, 3, 4>& PL = P[kl];
  const Eigen::Matrix<double, 3, 4>& PR = P[kr];
  if (!(PL(0, 0) > 0 && PL(1, 1) > 0)) throw InvalidArgument(calib + ": " + kl + " has a non-positive focal length");
  Sequence s;
  s.name = name.empty() ? DefaultName(dir) : name;
  s.source_path = dir;
  const std::string il = dir + (o.color ? "/image_2" : "/image_0"), ir = dir + (o.color ? "/image_3" : "/image_1");
  if (!IsDir(il)) throw IoError(il, "missing (not a KITTI odometry sequence folder)");
  // Frame count: times.txt when present, else the images.
  if (IsFile(times)) {
    n = 0;
    for (const auto& l : ReadLines(times)) {
      ++n;
      if (Blank(l)) continue;
      const auto c = Split(l, false);
      if (c.size() != 1) throw InvalidArgument(Where(times, n) + "expected one timestamp (s)");
      s.timestamps.push_back(ToDouble(c[0], Where(times, n)));
    }
  } else {
    int k = 0;
    while (IsFile(il + "/" + Fmt("%06d.png", k))) ++k;
    for (int i = 0; i < k; ++i) s.timestamps.push_back(i * 0.1);
  }
  s.num_frames = int(s.timestamps.size());
  if (s.num_frames == 0) throw InvalidArgument(dir + ": no frames (times.txt empty and no image_0/000000.png)");
  const Intrinsics K{PL(0, 0), PL(1, 1), PL(0, 2), PL(1, 2)};
  s.intrinsics.assign(size_t(s.num_frames), K);
  s.baseline = (PL(0, 3) - PR(0, 3)) / PL(0, 0);  // cam0/1: -P1[0,3] / P1[0,0] since P0[0,3] = 0
  // Ground truth: cam0 in the world of frame 0; camera c = [I | K^-1 P_c[:,3]] * T_c0w.
  std::string poses = o.poses_path;
  if (poses.empty()) {
    const std::string guess = (fs::path(dir).parent_path().parent_path() / "poses" / (fs::path(dir).filename().string() + ".txt")).string();
    if (IsFile(guess)) poses = guess;
  }
  if (!poses.empty()) {
    if (!IsFile(poses)) throw IoError(poses, "missing KITTI pose file");
    Eigen::Isometry3d T_cc0 = Eigen::Isometry3d::Identity();
    T_cc0.translation() = PL.leftCols<3>().inverse() * PL.col(3);
    n = 0;
    for (const auto& l : ReadLines(poses)) {
      ++n;
      if (Blank(l)) continue;
      const auto c = Split(l, false);
      if (c.size() != 12) throw InvalidArgument(Where(poses, n) + "expected 12 numbers (3x4 row-major)");
      Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
      for (int k = 0; k < 12; ++k) M(k / 4, k % 4) = ToDouble(c[size_t(k)], Where(poses, n));
      Eigen::Isometry3d T_wc = Eigen::Isometry3d::Identity();
      Eigen::JacobiSVD<Eigen::Matrix3d> svd(M.topLeftCorner<3, 3>(), Eigen::ComputeFullU | Eigen::ComputeFullV);
      T_wc.linear() = svd.matrixU() * svd.matrixV().transpose();
      T_wc.translation() = M.topRightCorner<3, 1>();
      s.gt_poses.push_back(geo::PoseToVec7(T_cc0 * T_wc.inverse()));
    }
    if (int(s.gt_poses.size()) != s.num_frames)
      throw InvalidArgument(poses + ": " + std::to_string(s.gt_poses.size()) + " poses for " +
                            std::to_string(s.num_frames) + " frames (times.txt)");
  }
  const std::string first = il + "/" + Fmt("%06d.png", 0);
  const DecodedImage probe = Imread(first, kImreadUnchanged, 0, 0);
  s.width = probe.width;
  s.height = probe.height;
  const int W = s.width, H = s.height;
  s.load_left = [il, W, H](int i) {
    const std::string p = il + "/" + Fmt("%06d.png", i);
    return ToRgb(Imread(p, kImreadUnchanged, W, H), p);
  };
  if (IsDir(ir))
    s.load_right = [ir, W, H](int i) {
      const std::string p = ir + "/" + Fmt("%06d.png", i);
      return ToRgb(Imread(p, kImreadUnchanged, W, H), p);
    };
  else
    s.baseline = 0;
  s.Validate();
  return s;
}

}  // namespace data
}  // namespace d3flow
