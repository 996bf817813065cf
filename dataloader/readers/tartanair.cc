// TartanAir reader: NED poses -> OpenCV axes and T_cw; our generator's extra files (readers.h).
#include "dataloader/readers.h"

#include <filesystem>
#include <sstream>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/npy.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

namespace {

ImageU8 NpyMask(const std::string& path, int w, int h) {
  const NpyArray a = ReadNpy(path);
  if (a.shape.size() != 2 || a.shape[0] != h || a.shape[1] != w)
    throw InvalidArgument(path + ": shape " + a.ShapeString() + ", expected (" + std::to_string(h) + ", " +
                          std::to_string(w) + ")");
  const auto v = a.ToDouble(path);
  ImageU8 out(w, h, 1);
  for (size_t i = 0; i < v.size(); ++i) out.data[i] = uint8_t(std::clamp(v[i], 0.0, 255.0));
  return out;
}


}  // namespace

Sequence ReadTartanAir(const std::string& dir_in, const std::string& name) {
  const std::string dir = fs::path(dir_in).lexically_normal().string();
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string d = dir + "/";
  if (!IsDir(d + "image_left")) throw IoError(d + "image_left", "missing (not a TartanAir sequence folder)");
  const std::string pose_path = d + "pose_left.txt";
  if (!IsFile(pose_path)) throw IoError(pose_path, "missing pose file");
  Sequence s;
  s.name = name.empty() ? DefaultName(dir) : name;
  s.source_path = dir;
  const Eigen::Matrix3d P = geo::NedToCv();
  int lineno = 0;
  for (const auto& l : ReadLines(pose_path)) {
    ++lineno;
    if (l.find_first_not_of(" \t") == std::string::npos) continue;
    std::istringstream in(l);
    geo::Pose7 v;
    for (auto& x : v)
      if (!(in >> x))
        throw InvalidArgument(pose_path + ":" + std::to_string(lineno) + ": expected 7 numbers tx ty tz qx qy qz qw");
    const Eigen::Isometry3d T_wc_ned = geo::PoseFromVec7(v);
    Eigen::Isometry3d T_wc = Eigen::Isometry3d::Identity();
    T_wc.linear() = P * T_wc_ned.linear() * P.transpose();
    T_wc.translation() = P * T_wc_ned.translation();
    s.gt_poses.push_back(geo::PoseToVec7(T_wc.inverse()));
  }
  s.num_frames = int(s.gt_poses.size());
  if (s.num_frames == 0) throw InvalidArgument(pose_path + ": no poses");
  for (int i = 0; i < s.num_frames; ++i) {
    const std::string p = d + Fmt("image_left/%06d_left.png", i);
    if (!IsFile(p)) throw IoError(p, "missing image (" + pose_path + " has " + std::to_string(s.num_frames) + " poses)");
  }
  const size_t nimg = CountFiles(d + "image_left", "_left.png");
  if (nimg != size_t(s.num_frames))
    throw InvalidArgument(pose_path + ": " + std::to_string(s.num_frames) + " poses but " + std::to_string(nimg) +
                          " images in " + d + "image_left (one pose line per frame expected)");
  const ImageU8 first = DecodeRgb(d + "image_left/000000_left.png", 0, 0);
  const int W = first.width, H = first.height;
  s.width = W;
  s.height = H;
  s.intrinsics.assign(size_t(s.num_frames), Intrinsics{320.0 * W / 640.0, 320.0 * H / 480.0, W / 2.0, H / 2.0});
  for (int i = 0; i < s.num_frames; ++i) s.timestamps.push_back(i / 10.0);
  s.load_left = [d, W, H](int i) { return DecodeRgb(d + Fmt("image_left/%06d_left.png", i), W, H); };
  const auto meta = ReadKeyValues(d + "d3flow_synth.txt");
  // Our generator records its intrinsics (they differ from TartanAir's rule with `--focal-scale`).
  if (meta.count("fx") && meta.count("fy") && meta.count("cx") && meta.count("cy"))
    s.intrinsics.assign(size_t(s.num_frames), Intrinsics{std::stod(meta.at("fx")), std::stod(meta.at("fy")),
                                                         std::stod(meta.at("cx")), std::stod(meta.at("cy"))});
  if (IsDir(d + "image_right") && CountFiles(d + "image_right", "_right.png") == size_t(s.num_frames)) {
    s.baseline = meta.count("baseline") ? std::stod(meta.at("baseline")) : 0.25;
    s.load_right = [d, W, H](int i) { return DecodeRgb(d + Fmt("image_right/%06d_right.png", i), W, H); };
  }
  if (IsDir(d + "depth_left"))
    s.load_depth = [d, W, H](int i) { return NpyImage(d + Fmt("depth_left/%06d_left_depth.npy", i), W, H, 1, false); };
  if (IsDir(d + "flow"))
    s.load_flow = [d, W, H](int i) { return NpyImage(d + Fmt2("flow/%06d_%06d_flow.npy", i, i + 1), W, H, 2, true); };
  if (IsDir(d + "dynamic_left")) {
    s.load_dynamic_mask = [d, W, H](int i) {
      return MaskFromPng(d + Fmt("dynamic_left/%06d_left_dynamic.png", i), W, H, true);
    };
  } else {
    s.load_dynamic_mask = [W, H](int) { return ImageU8(W, H, 1, 1); };  // TartanAir is static
  }
  // seg_left of real TartanAir holds semantic ids with no background class: only our generator's is an object mask.
  if (!meta.empty() && IsDir(d + "seg_left"))
    s.load_object_mask = [d, W, H](int i) { return NpyMask(d + Fmt("seg_left/%06d_left_seg.npy", i), W, H); };
  s.Validate();
  return s;
}

}  // namespace data
}  // namespace d3flow
