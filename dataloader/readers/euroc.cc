// EuRoC MAV reader: sensor.yaml, stereo pairs, rectification, interpolated body ground truth (readers.h).
#include "dataloader/readers.h"

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#endif

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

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
    s.gt_poses.assign(size_t(s.num_frames), geo::Pose7{0, 0, 0, 0, 0, 0, 1});
    for (int i = 0; i < s.num_frames; ++i) {
      Eigen::Isometry3d Twb;
      if (!PoseAt(gt_t, T_WB, s.timestamps[size_t(i)], o.max_gap, &Twb)) continue;
      s.gt_poses[size_t(i)] = geo::PoseToVec7(R_rect * (Twb * T_BS0).inverse());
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

}  // namespace data
}  // namespace d3flow
