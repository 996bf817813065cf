// TUM RGB-D reader: rgb/depth association, ground truth, fr1/fr2 undistortion (readers.h).
#include "dataloader/readers.h"

#include <algorithm>
#include <filesystem>
#include <memory>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

namespace {

// "timestamp filename" lists (TUM rgb.txt / depth.txt).
void ReadTimeList(const std::string& path, std::vector<double>* ts, std::vector<std::string>* files) {
  int n = 0;
  double last = -1e300;
  for (const auto& l : ReadLines(path)) {
    ++n;
    if (Blank(l)) continue;
    const auto c = Split(l, false);
    if (c.size() < 2) throw InvalidArgument(Where(path, n) + "expected 'timestamp filename'");
    const double t = ToDouble(c[0], Where(path, n));
    if (t < last) throw InvalidArgument(Where(path, n) + "timestamps must not decrease");
    last = t;
    ts->push_back(t);
    files->push_back(c[1]);
  }
}

}  // namespace

void TumOptions::Validate() const {
  const std::string o = "TumOptions";
  D3FLOW_CHECK_OPTION(camera >= 0 && camera <= 3, o, "camera", std::to_string(camera));
  D3FLOW_CHECK_OPTION(max_dt > 0 && max_dt < 1, o, "max_dt", std::to_string(max_dt));
  D3FLOW_CHECK_OPTION(!override_intrinsics || (intrinsics.fx > 0 && intrinsics.fy > 0), o, "intrinsics",
                      std::to_string(intrinsics.fx) + "," + std::to_string(intrinsics.fy));
}

CameraCalibration TumCalibration(int fr) {
  CameraCalibration c;
  c.width = 640;
  c.height = 480;
  if (fr == 1) {
    c.K = {517.306408, 516.469215, 318.643040, 255.313989};
    c.dist = {0.262383, -0.953104, -0.005358, 0.002628, 1.163314};
  } else if (fr == 2) {
    c.K = {520.908620, 521.007327, 325.141442, 249.701764};
    c.dist = {0.231222, -0.784899, -0.003257, -0.000105, 0.917205};
  } else if (fr == 3) {
    c.K = {535.4, 539.2, 320.1, 247.6};
  } else {
    throw InvalidArgument("TUM camera freiburg" + std::to_string(fr) + ": expected 1, 2 or 3");
  }
  return c;
}

Sequence ReadTum(const std::string& dir_in, const std::string& name, const TumOptions& o) {
  o.Validate();
  const std::string dir = Normal(dir_in);
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string rgb_list = dir + "/rgb.txt", depth_list = dir + "/depth.txt", gt_path = dir + "/groundtruth.txt";
  if (!IsFile(rgb_list)) throw IoError(rgb_list, "missing (not a TUM RGB-D folder)");
  CameraCalibration cal;
  if (o.override_intrinsics) {
    cal.K = o.intrinsics;
  } else {
    int fr = o.camera;
    if (fr == 0) {
      const std::string base = fs::path(dir).filename().string();
      for (int k = 1; k <= 3; ++k)
        if (base.find("freiburg" + std::to_string(k)) != std::string::npos ||
            base.find("fr" + std::to_string(k)) != std::string::npos)
          fr = k;
    }
    if (fr == 0)
      throw InvalidArgument(dir + ": cannot tell the TUM camera from the folder name (no 'freiburgN' / 'frN'); set "
                                  "TumOptions::camera");
    cal = TumCalibration(fr);
  }
  std::vector<double> rgb_t, depth_t;
  std::vector<std::string> rgb_f, depth_f, frame_depth;
  ReadTimeList(rgb_list, &rgb_t, &rgb_f);
  const bool use_depth = o.use_depth && IsFile(depth_list);
  if (use_depth) ReadTimeList(depth_list, &depth_t, &depth_f);
  Sequence s;
  s.name = name.empty() ? DefaultName(dir) : name;
  s.source_path = dir;
  std::vector<std::string> frame_rgb;
  for (size_t i = 0; i < rgb_t.size(); ++i) {
    if (use_depth) {
      const int j = Nearest(depth_t, rgb_t[i], o.max_dt);
      if (j < 0) continue;
      frame_depth.push_back(dir + "/" + depth_f[size_t(j)]);
    }
    frame_rgb.push_back(dir + "/" + rgb_f[i]);
    s.timestamps.push_back(rgb_t[i]);
  }
  if (frame_rgb.empty())
    throw InvalidArgument(rgb_list + ": no frame" + (use_depth ? " with a depth image within " +
                                                                     std::to_string(o.max_dt) + " s" : std::string()));
  s.num_frames = int(frame_rgb.size());
  s.intrinsics.assign(size_t(s.num_frames), cal.K);
  std::vector<bool> has_gt(size_t(s.num_frames), false);
  if (IsFile(gt_path)) {
    std::vector<double> gt_t;
    std::vector<geo::Pose7> gt_v;
    int n = 0;
    for (const auto& l : ReadLines(gt_path)) {
      ++n;
      if (Blank(l)) continue;
      const auto c = Split(l, false);
      if (c.size() != 8) throw InvalidArgument(Where(gt_path, n) + "expected 'timestamp tx ty tz qx qy qz qw'");
      gt_t.push_back(ToDouble(c[0], Where(gt_path, n)));
      geo::Pose7 v;
      for (int k = 0; k < 7; ++k) v[size_t(k)] = ToDouble(c[size_t(k) + 1], Where(gt_path, n));
      if (!gt_t.empty() && gt_t.size() > 1 && gt_t.back() < gt_t[gt_t.size() - 2])
        throw InvalidArgument(Where(gt_path, n) + "timestamps must not decrease");
      gt_v.push_back(v);
    }
    s.gt_poses.assign(size_t(s.num_frames), geo::Pose7{0, 0, 0, 0, 0, 0, 1});
    for (int i = 0; i < s.num_frames; ++i) {
      const int j = Nearest(gt_t, s.timestamps[size_t(i)], o.max_dt);
      if (j < 0) continue;
      // groundtruth.txt is camera -> world (T_wc) in the optical frame (OpenCV axes): invert only.
      s.gt_poses[size_t(i)] = geo::PoseToVec7(geo::PoseFromVec7(gt_v[size_t(j)]).inverse());
      has_gt[size_t(i)] = true;
    }
    TrimOrClear(s, has_gt, o.trim_to_groundtruth, &frame_rgb, &frame_depth, nullptr);
  }
  const bool distorted = std::any_of(cal.dist.begin(), cal.dist.end(), [](double d) { return d != 0; });
  std::shared_ptr<RemapMaps> maps;
  const int W = 640, H = 480;
  if (o.undistort && distorted) {
    maps = UndistortMaps(cal.K, cal.dist, W, H);
  }
  const DecodedImage probe = Imread(frame_rgb[0], kImreadColor, 0, 0);
  s.width = probe.width;
  s.height = probe.height;
  if (maps && (s.width != W || s.height != H))
    throw IoError(frame_rgb[0], "TUM images are 640x480; undistortion needs that size");
  const int w = s.width, h = s.height;
  auto rgb = std::make_shared<std::vector<std::string>>(frame_rgb);
  s.load_left = [rgb, maps, w, h](int i) {
    const std::string& p = (*rgb)[size_t(i)];
    ImageU8 im = ToRgb(Imread(p, kImreadColor, w, h), p);
    return maps ? RemapRgb(im, *maps) : im;
  };
  if (use_depth) {
    auto dep = std::make_shared<std::vector<std::string>>(frame_depth);
    s.load_depth = [dep, maps, w, h](int i) {
      const std::string& p = (*dep)[size_t(i)];
      ImageF32 d = DepthU16(Imread(p, kImreadUnchanged, w, h), p, 1.0 / 5000.0, -1);
      return maps ? RemapDepthNearest(d, *maps) : d;
    };
  }
  s.Validate();
  return s;
}

}  // namespace data
}  // namespace d3flow
