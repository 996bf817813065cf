// Virtual KITTI 2 reader: intrinsic.txt / extrinsic.txt tables, stereo baseline, centimetre depth (readers.h).
#include "dataloader/readers.h"

#include <array>
#include <filesystem>
#include <map>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

void Vkitti2Options::Validate() const {
  D3FLOW_CHECK_OPTION(camera == 0 || camera == 1, "Vkitti2Options", "camera", std::to_string(camera));
}

Sequence ReadVkitti2(const std::string& dir_in, const std::string& name, const Vkitti2Options& o) {
  o.Validate();
  const std::string dir = Normal(dir_in);
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string ipath = dir + "/intrinsic.txt", epath = dir + "/extrinsic.txt";
  if (!IsFile(ipath)) throw IoError(ipath, "missing (not a Virtual KITTI 2 scene/variation folder)");
  if (!IsFile(epath)) throw IoError(epath, "missing (not a Virtual KITTI 2 scene/variation folder)");
  // frame -> camera -> values
  auto table = [](const std::string& path, size_t ncols) {
    std::map<int, std::map<int, std::vector<double>>> t;
    int n = 0;
    bool header_seen = false;
    for (const auto& l : ReadLines(path)) {
      ++n;
      if (Blank(l)) continue;
      const auto c = Split(l, false);
      if (!header_seen && !c.empty() && c[0] == "frame") {  // "frame cameraID ..." header
        header_seen = true;
        continue;
      }
      if (c.size() != ncols + 2)
        throw InvalidArgument(Where(path, n) + "expected 'frame cameraID' + " + std::to_string(ncols) + " numbers");
      const int f = int(ToDouble(c[0], Where(path, n))), cam = int(ToDouble(c[1], Where(path, n)));
      std::vector<double> v;
      for (size_t k = 2; k < c.size(); ++k) v.push_back(ToDouble(c[k], Where(path, n)));
      if (t[f].count(cam)) throw InvalidArgument(Where(path, n) + "duplicate frame/camera");
      t[f][cam] = v;
    }
    return t;
  };
  const auto intr = table(ipath, 4), extr = table(epath, 16);
  const int cl = o.camera, cr = 1 - o.camera;
  Sequence s;
  s.name = name.empty() ? fs::path(dir).parent_path().filename().string() + "_" + fs::path(dir).filename().string() : name;
  s.source_path = dir;
  std::vector<int> frames;
  for (const auto& e : intr) frames.push_back(e.first);
  if (frames.empty()) throw InvalidArgument(ipath + ": no frames");
  for (size_t i = 0; i < frames.size(); ++i)
    if (frames[i] != int(i)) throw InvalidArgument(ipath + ": frames must be 0..N-1 without gaps (frame " +
                                                   std::to_string(frames[i]) + " at position " + std::to_string(i) + ")");
  s.num_frames = int(frames.size());
  std::vector<bool> have_right(frames.size(), false);
  double baseline_sum = 0;
  int baseline_n = 0;
  for (int f : frames) {
    auto it = intr.at(f).find(cl);
    if (it == intr.at(f).end()) throw InvalidArgument(ipath + ": frame " + std::to_string(f) + " has no camera " + std::to_string(cl));
    const auto& k = it->second;
    s.intrinsics.push_back({k[0], k[1], k[2], k[3]});
    s.timestamps.push_back(f / 10.0);
    auto ef = extr.find(f);
    if (ef == extr.end() || !ef->second.count(cl))
      throw InvalidArgument(epath + ": frame " + std::to_string(f) + " has no camera " + std::to_string(cl));
    std::array<double, 16> a;
    std::copy(ef->second.at(cl).begin(), ef->second.at(cl).end(), a.begin());
    const Eigen::Isometry3d T_cw = FromRowMajor16(a);
    s.gt_poses.push_back(geo::PoseToVec7(T_cw));
    if (ef->second.count(cr)) {
      std::copy(ef->second.at(cr).begin(), ef->second.at(cr).end(), a.begin());
      const Eigen::Isometry3d T_rl = FromRowMajor16(a) * T_cw.inverse();  // left camera -> right camera
      baseline_sum += -T_rl.translation().x();
      ++baseline_n;
    }
  }
  const std::string rgb_l = dir + "/frames/rgb/Camera_" + std::to_string(cl), rgb_r = dir + "/frames/rgb/Camera_" + std::to_string(cr);
  const std::string dep_l = dir + "/frames/depth/Camera_" + std::to_string(cl);
  if (!IsDir(rgb_l)) throw IoError(rgb_l, "missing (Virtual KITTI 2 layout frames/rgb/Camera_N)");
  const DecodedImage probe = Imread(rgb_l + "/" + Fmt("rgb_%05d.jpg", 0), kImreadColor, 0, 0);
  s.width = probe.width;
  s.height = probe.height;
  const int W = s.width, H = s.height;
  s.load_left = [rgb_l, W, H](int i) {
    const std::string p = rgb_l + "/" + Fmt("rgb_%05d.jpg", i);
    return ToRgb(Imread(p, kImreadColor, W, H), p);
  };
  const double baseline = baseline_n ? baseline_sum / baseline_n : 0;
  if (IsDir(rgb_r) && baseline > 0) {  // the other camera is a right camera only when it sits to the right
    s.baseline = baseline;
    s.load_right = [rgb_r, W, H](int i) {
      const std::string p = rgb_r + "/" + Fmt("rgb_%05d.jpg", i);
      return ToRgb(Imread(p, kImreadColor, W, H), p);
    };
  }
  if (IsDir(dep_l))
    s.load_depth = [dep_l, W, H](int i) {
      const std::string p = dep_l + "/" + Fmt("depth_%05d.png", i);
      return DepthU16(Imread(p, kImreadUnchanged, W, H), p, 0.01, 65535);
    };
  s.Validate();
  return s;
}

}  // namespace data
}  // namespace d3flow
