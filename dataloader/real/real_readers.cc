// TUM RGB-D, EuRoC, KITTI odometry and Virtual KITTI 2 readers: parsing, association, rectification and the
// conversion to OpenCV axes and T_cw at the edge.
#include "dataloader/real/real_readers.h"

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#endif

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <sstream>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/image_io.h"
#include "dataloader/rectify.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;

namespace {

std::string Where(const std::string& path, int line) { return path + ":" + std::to_string(line) + ": "; }

bool Blank(const std::string& l) {
  const size_t p = l.find_first_not_of(" \t\r");
  return p == std::string::npos || l[p] == '#';
}

std::string DefaultName(const std::string& dir) {
  std::string n = fs::path(dir).lexically_normal().filename().string();
  if (n.empty()) n = fs::path(dir).lexically_normal().parent_path().filename().string();
  return n.empty() ? "seq" : n;
}

std::string Normal(const std::string& dir) {
  std::string d = fs::path(dir).lexically_normal().string();
  while (d.size() > 1 && d.back() == '/') d.pop_back();
  return d;
}

// Any 8/16-bit grey or colour image -> RGB u8 (16-bit scaled down by 256, rounded, as cv::Mat::convertTo).
ImageU8 ToRgb(const DecodedImage& m, const std::string& path) {
  if (m.channels != 1 && m.channels != 3 && m.channels != 4)
    throw IoError(path, "unsupported channel count " + std::to_string(m.channels));
  ImageU8 out(m.width, m.height, 3);
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x)
      for (int c = 0; c < 3; ++c) {
        const int v = m.at(y, x, m.channels == 1 ? 0 : c);
        out.at(y, x, c) = m.bit_depth == 16 ? uint8_t(std::min(255L, std::lrint(v / 256.0))) : uint8_t(v);
      }
  return out;
}

enum ImreadFlag { kImreadColor, kImreadUnchanged };

DecodedImage Imread(const std::string& path, ImreadFlag flags, int want_w, int want_h) {
  return ReadImageFile(path, flags == kImreadColor ? ImageRead::kColor : ImageRead::kUnchanged, want_w, want_h);
}

// uint16 depth PNG -> metres (v * scale), `invalid` raw value -> 0.
ImageF32 DepthU16(const DecodedImage& m, const std::string& path, double scale, int invalid) {
  if (m.bit_depth != 16 || m.channels != 1) throw IoError(path, "depth must be a 1-channel uint16 PNG");
  ImageF32 out(m.width, m.height, 1);
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      const int v = m.at(y, x);
      out.at(y, x) = (v == 0 || v == invalid) ? 0.f : float(v * scale);
    }
  return out;
}

// Columns of a whitespace (or comma) separated line.
std::vector<std::string> Split(const std::string& l, bool comma) {
  std::string s = l;
  if (comma) std::replace(s.begin(), s.end(), ',', ' ');
  std::istringstream in(s);
  std::vector<std::string> out;
  std::string t;
  while (in >> t) out.push_back(t);
  return out;
}

double ToDouble(const std::string& s, const std::string& where) {
  try {
    size_t k = 0;
    const double v = std::stod(s, &k);
    if (k != s.size()) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw InvalidArgument(where + "'" + s + "' is not a number");
  }
}

// Nearest index of `t` in sorted `ts` within max_dt, or -1.
int Nearest(const std::vector<double>& ts, double t, double max_dt) {
  if (ts.empty()) return -1;
  auto it = std::lower_bound(ts.begin(), ts.end(), t);
  int best = -1;
  double bd = max_dt;
  for (auto j : {it - ts.begin() - 1, it - ts.begin()})
    if (j >= 0 && j < long(ts.size()) && std::abs(ts[size_t(j)] - t) <= bd) {
      bd = std::abs(ts[size_t(j)] - t);
      best = int(j);
    }
  return best;
}

Eigen::Isometry3d Interpolate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double s) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(a.rotation()).slerp(s, Eigen::Quaterniond(b.rotation())).toRotationMatrix();
  T.translation() = (1 - s) * a.translation() + s * b.translation();
  return T;
}

// Pose at t by interpolation between bracketing samples (at most max_gap apart, or within max_gap of one sample).
bool PoseAt(const std::vector<double>& ts, const std::vector<Eigen::Isometry3d>& T, double t, double max_gap,
            Eigen::Isometry3d* out) {
  if (ts.empty()) return false;
  auto it = std::lower_bound(ts.begin(), ts.end(), t);
  const long j = it - ts.begin();
  if (j < long(ts.size()) && std::abs(ts[size_t(j)] - t) < 1e-9) {
    *out = T[size_t(j)];
    return true;
  }
  if (j > 0 && j < long(ts.size()) && ts[size_t(j)] - ts[size_t(j - 1)] <= max_gap) {
    const double s = (t - ts[size_t(j - 1)]) / (ts[size_t(j)] - ts[size_t(j - 1)]);
    *out = Interpolate(T[size_t(j - 1)], T[size_t(j)], s);
    return true;
  }
  const int k = Nearest(ts, t, max_gap / 2);
  if (k < 0) return false;
  *out = T[size_t(k)];
  return true;
}

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
cv::Mat ToCvK(const Intrinsics& K) {
  return (cv::Mat_<double>(3, 3) << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1);
}

struct RemapMaps {
  cv::Mat map1, map2;
};

ImageU8 RemapRgb(const ImageU8& in, const RemapMaps& m) {
  cv::Mat src(in.height, in.width, CV_8UC3, const_cast<uint8_t*>(in.data.data()));
  ImageU8 out(m.map1.cols, m.map1.rows, 3);
  cv::Mat dst(out.height, out.width, CV_8UC3, out.data.data());
  cv::remap(src, dst, m.map1, m.map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

ImageF32 RemapDepthNearest(const ImageF32& in, const RemapMaps& m) {
  cv::Mat src(in.height, in.width, CV_32FC1, const_cast<float*>(in.data.data()));
  ImageF32 out(m.map1.cols, m.map1.rows, 1);
  cv::Mat dst(out.height, out.width, CV_32FC1, out.data.data());
  cv::remap(src, dst, m.map1, m.map2, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  return out;
}

// Undistortion maps (no rectification, new camera = K) as cv::initUndistortRectifyMap.
std::shared_ptr<RemapMaps> UndistortMaps(const Intrinsics& K, const std::array<double, 5>& dist, int W, int H) {
  auto maps = std::make_shared<RemapMaps>();
  cv::initUndistortRectifyMap(ToCvK(K), cv::Mat(1, 5, CV_64F, const_cast<double*>(dist.data())).clone(), cv::Mat(),
                              ToCvK(K), cv::Size(W, H), CV_32FC1, maps->map1, maps->map2);
  return maps;
}
#else
// Without OpenCV (the GPU machine's build): dataloader/rectify.h, OpenCV's maps and remaps step for step.
using RemapMaps = RemapTable;

std::shared_ptr<RemapMaps> UndistortMaps(const Intrinsics& K, const std::array<double, 5>& d, int W, int H) {
  Eigen::Matrix3d Kc;
  Kc << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1;
  return std::make_shared<RemapMaps>(UndistortRectifyMap(K, d, Eigen::Matrix3d::Identity(), Kc, W, H));
}
ImageU8 RemapRgb(const ImageU8& in, const RemapMaps& m) { return RemapBilinear(in, m); }
ImageF32 RemapDepthNearest(const ImageF32& in, const RemapMaps& m) { return RemapNearest(in, m); }
#endif

void TrimOrClear(Sequence& s, std::vector<bool>& has_gt, bool trim, std::vector<std::string>* a,
                 std::vector<std::string>* b, std::vector<std::string>* c) {
  const bool all = std::all_of(has_gt.begin(), has_gt.end(), [](bool x) { return x; });
  if (all) return;
  if (!trim) {
    s.gt_poses.clear();
    return;
  }
  Sequence t = s;
  t.intrinsics.clear();
  t.timestamps.clear();
  t.gt_poses.clear();
  std::vector<std::string> na, nb, nc;
  for (size_t i = 0; i < has_gt.size(); ++i) {
    if (!has_gt[i]) continue;
    t.intrinsics.push_back(s.intrinsics[i]);
    t.timestamps.push_back(s.timestamps[i]);
    t.gt_poses.push_back(s.gt_poses[i]);
    if (a) na.push_back((*a)[i]);
    if (b && !b->empty()) nb.push_back((*b)[i]);
    if (c && !c->empty()) nc.push_back((*c)[i]);
  }
  t.num_frames = int(t.timestamps.size());
  s = t;
  if (a) *a = na;
  if (b) *b = nb;
  if (c) *c = nc;
  has_gt.assign(size_t(s.num_frames), true);
}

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

// ---- kinds ---------------------------------------------------------------------------------------------------

RealDatasetKind ParseRealDatasetKind(const std::string& s) {
  if (s == "tum") return RealDatasetKind::kTum;
  if (s == "euroc") return RealDatasetKind::kEuroc;
  if (s == "kitti") return RealDatasetKind::kKitti;
  if (s == "vkitti2") return RealDatasetKind::kVkitti2;
  throw InvalidArgument("dataset kind '" + s + "': expected tum, euroc, kitti or vkitti2");
}
std::string RealDatasetKindName(RealDatasetKind k) {
  switch (k) {
    case RealDatasetKind::kTum: return "tum";
    case RealDatasetKind::kEuroc: return "euroc";
    case RealDatasetKind::kKitti: return "kitti";
    case RealDatasetKind::kVkitti2: return "vkitti2";
  }
  return "?";
}

// ---- TUM ---------------------------------------------------------------------------------------------------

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
    std::vector<Pose7> gt_v;
    int n = 0;
    for (const auto& l : ReadLines(gt_path)) {
      ++n;
      if (Blank(l)) continue;
      const auto c = Split(l, false);
      if (c.size() != 8) throw InvalidArgument(Where(gt_path, n) + "expected 'timestamp tx ty tz qx qy qz qw'");
      gt_t.push_back(ToDouble(c[0], Where(gt_path, n)));
      Pose7 v;
      for (int k = 0; k < 7; ++k) v[size_t(k)] = ToDouble(c[size_t(k) + 1], Where(gt_path, n));
      if (!gt_t.empty() && gt_t.size() > 1 && gt_t.back() < gt_t[gt_t.size() - 2])
        throw InvalidArgument(Where(gt_path, n) + "timestamps must not decrease");
      gt_v.push_back(v);
    }
    s.gt_poses.assign(size_t(s.num_frames), Pose7{0, 0, 0, 0, 0, 0, 1});
    for (int i = 0; i < s.num_frames; ++i) {
      const int j = Nearest(gt_t, s.timestamps[size_t(i)], o.max_dt);
      if (j < 0) continue;
      // groundtruth.txt is camera -> world (T_wc) in the optical frame (OpenCV axes): invert only.
      s.gt_poses[size_t(i)] = PoseToVec7(PoseFromVec7(gt_v[size_t(j)]).inverse());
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

// ---- EuRoC -------------------------------------------------------------------------------------------------

void EurocOptions::Validate() const {
  const std::string o = "EurocOptions";
  D3FLOW_CHECK_OPTION(alpha >= -1 && alpha <= 1, o, "alpha", std::to_string(alpha));
  D3FLOW_CHECK_OPTION(max_gap > 0 && max_gap < 1, o, "max_gap", std::to_string(max_gap));
}

EurocCamera ReadEurocSensorYaml(const std::string& path) {
  if (!IsFile(path)) throw IoError(path, "missing sensor.yaml");
  const auto lines = ReadLines(path);
  // Numbers of a "[a, b, ...]" list starting on line i (may span lines); returns them and the line count used.
  auto list_at = [&](size_t i, const std::string& key, size_t* used) {
    std::string acc;
    size_t k = i;
    const size_t open = lines[i].find('[');
    if (open == std::string::npos) throw InvalidArgument(Where(path, int(i) + 1) + key + ": expected a [..] list");
    acc = lines[i].substr(open + 1);
    while (acc.find(']') == std::string::npos) {
      if (++k >= lines.size()) throw InvalidArgument(Where(path, int(i) + 1) + key + ": unterminated [ list");
      acc += " " + lines[k];
    }
    acc = acc.substr(0, acc.find(']'));
    const size_t hash = acc.find('#');
    if (hash != std::string::npos) acc = acc.substr(0, hash);
    std::vector<double> v;
    for (const auto& t : Split(acc, true)) v.push_back(ToDouble(t, Where(path, int(i) + 1) + key + ": "));
    *used = k - i + 1;
    return v;
  };
  EurocCamera cam;
  bool have_T = false, have_K = false, have_D = false, have_res = false;
  bool in_T = false;
  for (size_t i = 0; i < lines.size(); ++i) {
    std::string l = lines[i];
    const size_t hash = l.find('#');
    const std::string code = hash == std::string::npos ? l : l.substr(0, hash);
    const size_t colon = code.find(':');
    if (colon == std::string::npos) continue;
    std::string key = code.substr(0, colon);
    key.erase(0, key.find_first_not_of(" \t"));
    key.erase(key.find_last_not_of(" \t") + 1);
    const bool indented = !l.empty() && (l[0] == ' ' || l[0] == '\t');
    if (!indented) in_T = key == "T_BS";
    size_t used = 1;
    if (in_T && key == "data") {
      const auto v = list_at(i, "T_BS.data", &used);
      if (v.size() != 16) throw InvalidArgument(Where(path, int(i) + 1) + "T_BS.data: expected 16 numbers, got " +
                                                std::to_string(v.size()));
      std::copy(v.begin(), v.end(), cam.T_BS.begin());
      have_T = true;
    } else if (!indented && key == "intrinsics") {
      const auto v = list_at(i, key, &used);
      if (v.size() != 4) throw InvalidArgument(Where(path, int(i) + 1) + "intrinsics: expected [fu, fv, cu, cv]");
      cam.calib.K = {v[0], v[1], v[2], v[3]};
      have_K = true;
    } else if (!indented && key == "distortion_coefficients") {
      const auto v = list_at(i, key, &used);
      if (v.size() < 4 || v.size() > 5)
        throw InvalidArgument(Where(path, int(i) + 1) + "distortion_coefficients: expected [k1, k2, p1, p2(, k3)]");
      for (size_t k = 0; k < v.size(); ++k) cam.calib.dist[k] = v[k];
      have_D = true;
    } else if (!indented && key == "resolution") {
      const auto v = list_at(i, key, &used);
      if (v.size() != 2) throw InvalidArgument(Where(path, int(i) + 1) + "resolution: expected [width, height]");
      cam.calib.width = int(v[0]);
      cam.calib.height = int(v[1]);
      have_res = true;
    } else if (!indented && key == "distortion_model") {
      std::string m = code.substr(colon + 1);
      m.erase(0, m.find_first_not_of(" \t"));
      m.erase(m.find_last_not_of(" \t\r") + 1);
      if (m != "radial-tangential" && m != "radtan")
        throw InvalidArgument(Where(path, int(i) + 1) + "distortion_model '" + m + "': only radial-tangential");
    } else if (!indented && key == "camera_model") {
      std::string m = code.substr(colon + 1);
      m.erase(0, m.find_first_not_of(" \t"));
      m.erase(m.find_last_not_of(" \t\r") + 1);
      if (m != "pinhole") throw InvalidArgument(Where(path, int(i) + 1) + "camera_model '" + m + "': only pinhole");
    }
    i += used - 1;
  }
  if (!have_T) throw InvalidArgument(path + ": T_BS.data missing");
  if (!have_K) throw InvalidArgument(path + ": intrinsics missing");
  if (!have_D) throw InvalidArgument(path + ": distortion_coefficients missing");
  if (!have_res) throw InvalidArgument(path + ": resolution missing");
  return cam;
}

namespace {

Eigen::Isometry3d FromRowMajor16(const std::array<double, 16>& a) {
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = a[size_t(r * 4 + c)];
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  // Re-orthonormalise (files carry ~1e-9 rounding).
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M.topLeftCorner<3, 3>(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  T.linear() = svd.matrixU() * svd.matrixV().transpose();
  T.translation() = M.topRightCorner<3, 1>();
  return T;
}

struct EurocList {
  std::vector<int64_t> ns;
  std::vector<std::string> files;
};
EurocList ReadEurocCsv(const std::string& path) {
  if (!IsFile(path)) throw IoError(path, "missing (not an EuRoC camera folder)");
  EurocList out;
  int n = 0;
  for (const auto& l : ReadLines(path)) {
    ++n;
    if (Blank(l)) continue;
    const auto c = Split(l, true);
    if (c.size() < 2) throw InvalidArgument(Where(path, n) + "expected 'timestamp [ns],filename'");
    try {
      size_t k = 0;
      out.ns.push_back(std::stoll(c[0], &k));
      if (k != c[0].size()) throw std::invalid_argument(c[0]);
    } catch (const std::exception&) {
      throw InvalidArgument(Where(path, n) + "'" + c[0] + "' is not an integer timestamp in ns");
    }
    if (out.ns.size() > 1 && out.ns.back() <= out.ns[out.ns.size() - 2])
      throw InvalidArgument(Where(path, n) + "timestamps must increase");
    out.files.push_back(c[1]);
  }
  return out;
}

}  // namespace

Sequence ReadEuroc(const std::string& dir_in, const std::string& name, const EurocOptions& o) {
  o.Validate();
  std::string dir = Normal(dir_in);
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string mav = IsDir(dir + "/mav0") ? dir + "/mav0" : dir;
  const EurocCamera c0 = ReadEurocSensorYaml(mav + "/cam0/sensor.yaml");
  const EurocCamera c1 = ReadEurocSensorYaml(mav + "/cam1/sensor.yaml");
  const EurocList l0 = ReadEurocCsv(mav + "/cam0/data.csv"), l1 = ReadEurocCsv(mav + "/cam1/data.csv");
  Sequence s;
  s.name = name.empty() ? DefaultName(fs::path(mav).filename() == "mav0" ? fs::path(mav).parent_path().string() : dir)
                        : name;
  s.source_path = dir;
  std::vector<std::string> left, right;
  std::vector<int64_t> ns;
  std::map<int64_t, std::string> r;
  for (size_t k = 0; k < l1.ns.size(); ++k) r[l1.ns[k]] = l1.files[k];
  for (size_t k = 0; k < l0.ns.size(); ++k) {
    auto it = r.find(l0.ns[k]);
    if (it == r.end()) continue;
    left.push_back(mav + "/cam0/data/" + l0.files[k]);
    right.push_back(mav + "/cam1/data/" + it->second);
    ns.push_back(l0.ns[k]);
  }
  if (ns.empty()) throw InvalidArgument(mav + "/cam0/data.csv: no timestamp shared with cam1/data.csv");
  s.num_frames = int(ns.size());
  for (int64_t t : ns) s.timestamps.push_back(double(t) * 1e-9);
  const int W = c0.calib.width, H = c0.calib.height;
  if (c1.calib.width != W || c1.calib.height != H) throw InvalidArgument(mav + "/cam1/sensor.yaml: resolution differs from cam0");
  s.width = W;
  s.height = H;
  // Stereo geometry: X_c1 = T_c1c0 X_c0 with T_c1c0 = T_BS1^-1 T_BS0.
  const Eigen::Isometry3d T_BS0 = FromRowMajor16(c0.T_BS), T_BS1 = FromRowMajor16(c1.T_BS);
  const Eigen::Isometry3d T_c1c0 = T_BS1.inverse() * T_BS0;
  Eigen::Matrix3d R_rect0 = Eigen::Matrix3d::Identity();
  std::shared_ptr<RemapMaps> m0, m1;
  if (o.rectify) {
#ifndef D3FLOW_DATALOADER_HAS_OPENCV
    // dataloader/rectify.h: cv::stereoRectify + initUndistortRectifyMap without OpenCV.
    const StereoRectification r = StereoRectify(c0.calib.K, c0.calib.dist, c1.calib.K, c1.calib.dist, W, H,
                                                T_c1c0.linear(), T_c1c0.translation(), o.alpha);
    m0 = std::make_shared<RemapMaps>(UndistortRectifyMap(c0.calib.K, c0.calib.dist, r.R1, r.P1.leftCols<3>(), W, H));
    m1 = std::make_shared<RemapMaps>(UndistortRectifyMap(c1.calib.K, c1.calib.dist, r.R2, r.P2.leftCols<3>(), W, H));
    s.intrinsics.assign(size_t(s.num_frames), Intrinsics{r.P1(0, 0), r.P1(1, 1), r.P1(0, 2), r.P1(1, 2)});
    s.baseline = -r.P2(0, 3) / r.P2(0, 0);
    R_rect0 = r.R1;
#else
    cv::Mat R(3, 3, CV_64F), T(3, 1, CV_64F);
    for (int a = 0; a < 3; ++a) {
      T.at<double>(a) = T_c1c0.translation()(a);
      for (int b = 0; b < 3; ++b) R.at<double>(a, b) = T_c1c0.linear()(a, b);
    }
    const cv::Mat K0 = ToCvK(c0.calib.K), K1 = ToCvK(c1.calib.K);
    const cv::Mat D0 = cv::Mat(1, 5, CV_64F, const_cast<double*>(c0.calib.dist.data())).clone();
    const cv::Mat D1 = cv::Mat(1, 5, CV_64F, const_cast<double*>(c1.calib.dist.data())).clone();
    cv::Mat R0, R1, P0, P1, Q;
    cv::stereoRectify(K0, D0, K1, D1, cv::Size(W, H), R, T, R0, R1, P0, P1, Q, cv::CALIB_ZERO_DISPARITY, o.alpha,
                      cv::Size(W, H));
    m0 = std::make_shared<RemapMaps>();
    m1 = std::make_shared<RemapMaps>();
    cv::initUndistortRectifyMap(K0, D0, R0, P0, cv::Size(W, H), CV_32FC1, m0->map1, m0->map2);
    cv::initUndistortRectifyMap(K1, D1, R1, P1, cv::Size(W, H), CV_32FC1, m1->map1, m1->map2);
    const Intrinsics K{P0.at<double>(0, 0), P0.at<double>(1, 1), P0.at<double>(0, 2), P0.at<double>(1, 2)};
    s.intrinsics.assign(size_t(s.num_frames), K);
    s.baseline = -P1.at<double>(0, 3) / P1.at<double>(0, 0);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) R_rect0(a, b) = R0.at<double>(a, b);
#endif
  } else {
    s.intrinsics.assign(size_t(s.num_frames), c0.calib.K);
    s.baseline = T_c1c0.inverse().translation().norm();  // the raw pair is not rectified: informative only
  }
  // Ground truth: body poses, q w-first; T_cw(rect) = R_rect0 * (T_WB T_BS0)^-1.
  const std::string gt_path = mav + "/state_groundtruth_estimate0/data.csv";
  if (IsFile(gt_path)) {
    std::vector<double> gt_t;
    std::vector<Eigen::Isometry3d> T_WB;
    int n = 0;
    for (const auto& l : ReadLines(gt_path)) {
      ++n;
      if (Blank(l)) continue;
      const auto c = Split(l, true);
      if (c.size() < 8)
        throw InvalidArgument(Where(gt_path, n) + "expected 'timestamp, p_RS_R x y z, q_RS w x y z, ...'");
      double v[8];
      for (int k = 0; k < 8; ++k) v[k] = ToDouble(c[size_t(k)], Where(gt_path, n));
      gt_t.push_back(v[0] * 1e-9);
      if (gt_t.size() > 1 && gt_t.back() <= gt_t[gt_t.size() - 2])
        throw InvalidArgument(Where(gt_path, n) + "timestamps must increase");
      Eigen::Quaterniond q(v[4], v[5], v[6], v[7]);  // w first
      if (q.norm() < 1e-9) throw InvalidArgument(Where(gt_path, n) + "zero quaternion");
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = q.normalized().toRotationMatrix();
      T.translation() = Eigen::Vector3d(v[1], v[2], v[3]);
      T_WB.push_back(T);
    }
    Eigen::Isometry3d R_rect = Eigen::Isometry3d::Identity();
    R_rect.linear() = R_rect0;
    std::vector<bool> has_gt(size_t(s.num_frames), false);
    s.gt_poses.assign(size_t(s.num_frames), Pose7{0, 0, 0, 0, 0, 0, 1});
    for (int i = 0; i < s.num_frames; ++i) {
      Eigen::Isometry3d Twb;
      if (!PoseAt(gt_t, T_WB, s.timestamps[size_t(i)], o.max_gap, &Twb)) continue;
      s.gt_poses[size_t(i)] = PoseToVec7(R_rect * (Twb * T_BS0).inverse());
      has_gt[size_t(i)] = true;
    }
    TrimOrClear(s, has_gt, o.trim_to_groundtruth, &left, &right, nullptr);
  }
  auto lp = std::make_shared<std::vector<std::string>>(left), rp = std::make_shared<std::vector<std::string>>(right);
  s.load_left = [lp, m0, W, H](int i) {
    const std::string& p = (*lp)[size_t(i)];
    const ImageU8 im = ToRgb(Imread(p, kImreadUnchanged, W, H), p);
    return m0 ? RemapRgb(im, *m0) : im;
  };
  s.load_right = [rp, m1, W, H](int i) {
    const std::string& p = (*rp)[size_t(i)];
    const ImageU8 im = ToRgb(Imread(p, kImreadUnchanged, W, H), p);
    return m1 ? RemapRgb(im, *m1) : im;
  };
  s.Validate();
  return s;
}

// ---- KITTI -------------------------------------------------------------------------------------------------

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
      s.gt_poses.push_back(PoseToVec7(T_cc0 * T_wc.inverse()));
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

// ---- Virtual KITTI 2 ---------------------------------------------------------------------------------------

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
    s.gt_poses.push_back(PoseToVec7(T_cw));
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

// ---- dispatch and discovery --------------------------------------------------------------------------------

Sequence ReadRealSequence(RealDatasetKind kind, const std::string& dir, const std::string& name) {
  switch (kind) {
    case RealDatasetKind::kTum: return ReadTum(dir, name);
    case RealDatasetKind::kEuroc: return ReadEuroc(dir, name);
    case RealDatasetKind::kKitti: return ReadKitti(dir, name);
    case RealDatasetKind::kVkitti2: return ReadVkitti2(dir, name);
  }
  throw InvalidArgument("ReadRealSequence: unknown kind");
}

std::vector<SequenceDir> FindRealSequences(RealDatasetKind kind, const std::string& root_in) {
  const fs::path root = fs::path(Normal(root_in));
  if (!IsDir(root.string())) throw IoError(root.string(), "no such directory");
  auto is_seq = [&](const fs::path& p) {
    switch (kind) {
      case RealDatasetKind::kTum: return IsFile((p / "rgb.txt").string());
      case RealDatasetKind::kEuroc:
        return IsFile((p / "mav0/cam0/data.csv").string()) ||
               (p.filename() != "mav0" && IsFile((p / "cam0/data.csv").string()) && IsFile((p / "cam1/data.csv").string()));
      case RealDatasetKind::kKitti:
        return IsFile((p / "calib.txt").string()) && (IsDir((p / "image_0").string()) || IsDir((p / "image_2").string()));
      case RealDatasetKind::kVkitti2: return IsFile((p / "intrinsic.txt").string()) && IsDir((p / "frames").string());
    }
    return false;
  };
  auto name_of = [&](const fs::path& p) {
    std::string rel = fs::relative(p, root).string();
    if (rel == ".") rel = kind == RealDatasetKind::kVkitti2
                              ? p.parent_path().filename().string() + "_" + p.filename().string()
                              : DefaultName(p.string());
    std::replace(rel.begin(), rel.end(), '/', '_');
    return rel;
  };
  if (is_seq(root)) return {{root.string(), name_of(root)}};
  std::vector<SequenceDir> out;
  WalkDirs(root.string(), 6, [&](const std::string& dir, int) {
    const fs::path p(dir);
    if (!is_seq(p)) return true;
    out.push_back({p.string(), name_of(p)});
    return false;
  });
  std::sort(out.begin(), out.end(), [](const SequenceDir& a, const SequenceDir& b) { return a.name < b.name; });
  if (out.empty()) throw IoError(root.string(), "holds no " + RealDatasetKindName(kind) + " sequence");
  return out;
}

}  // namespace data
}  // namespace d3flow
