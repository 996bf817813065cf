// Readers on the shipped real data: KITTI 00 frames 0-5 (calibration, poses, a disparity-based warp) and EuRoC
// V1_01's first 12 stereo frames (rectified rows align, body-to-camera transform applied).
// Data: $D3FLOW_SHARED_DATA or D3FLOW_SOURCE_DIR/../shared/data; tests skip when it is absent (fail under CI=true,
// tests/shared_data.h).
#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers.h"
#include "tests/dataloader/test_util.h"
#include "tests/shared_data.h"

namespace d3flow {
namespace data {
namespace {

namespace fs = std::filesystem;
using testing::ScratchDir;

void Link(const std::string& target, const std::string& link) {
  std::error_code ec;
  fs::create_symlink(fs::absolute(target), link, ec);
  ASSERT_FALSE(ec) << link << ": " << ec.message();
}

cv::Mat Grey(const ImageU8& im) {
  cv::Mat m(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), g;
  cv::cvtColor(m, g, cv::COLOR_RGB2GRAY);
  return g;
}

// ---- KITTI 00 ----------------------------------------------------------------------------------------------

// The shipped folder is flat; build sequences/00/{image_0,image_1,calib.txt,times.txt} + poses/00.txt from it.
std::string KittiLayout(const std::string& src, const std::string& root) {
  const std::string d = root + "/sequences/00";
  MakeDirs(d + "/image_0");
  MakeDirs(d + "/image_1");
  MakeDirs(root + "/poses");
  for (int i = 0; i < 6; ++i) Link(src + "/" + Fmt("%06d.png", i), d + "/image_0/" + Fmt("%06d.png", i));
  Link(src + "/000000_right.png", d + "/image_1/000000.png");
  // KITTI's calib.txt of sequences 00-02 (the README's fx, cx, cy, bf).
  std::ofstream(d + "/calib.txt")
      << "P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 0.000000000000e+00 "
         "7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 "
         "1.000000000000e+00 0.000000000000e+00\n"
      << "P1: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 -3.861448000000e+02 0.000000000000e+00 "
         "7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 "
         "1.000000000000e+00 0.000000000000e+00\n";
  fs::copy_file(src + "/KITTI_00_times_first6_from_evo.txt", d + "/times.txt");
  fs::copy_file(src + "/KITTI_00_gt_first6_from_evo.txt", root + "/poses/00.txt");
  return d;
}

TEST(RealData, Kitti00CalibrationPosesAndDisparityWarp) {
  D3FLOW_REQUIRE_SHARED_DATA("kitti00_first6");
  const std::string src = shared_data::Path("kitti00_first6");
  ScratchDir dir("kitti00");
  const Sequence s = ReadKitti(KittiLayout(src, dir.path));
  ASSERT_EQ(s.num_frames, 6);
  EXPECT_EQ(s.width, 1241);
  EXPECT_EQ(s.height, 376);
  EXPECT_DOUBLE_EQ(s.intrinsics[0].fx, 718.856);
  EXPECT_DOUBLE_EQ(s.intrinsics[0].fy, 718.856);
  EXPECT_DOUBLE_EQ(s.intrinsics[0].cx, 607.1928);
  EXPECT_DOUBLE_EQ(s.intrinsics[0].cy, 185.2157);
  EXPECT_NEAR(s.baseline, 0.5372, 1e-4);
  EXPECT_NEAR(s.timestamps[1], 0.1037359, 1e-7);
  // Frame 1's camera centre in the world (= frame 0's camera) is the file's translation column.
  const Eigen::Isometry3d T_wc1 = geo::PoseFromVec7(s.gt_poses[1]).inverse();
  EXPECT_NEAR(T_wc1.translation().x(), -4.690294e-02, 1e-6);
  EXPECT_NEAR(T_wc1.translation().y(), -2.839928e-02, 1e-6);
  EXPECT_NEAR(T_wc1.translation().z(), 8.586941e-01, 1e-6);
  EXPECT_LT(geo::PoseFromVec7(s.gt_poses[0]).translation().norm(), 1e-9);
  std::printf("kitti00: fx %.3f cx %.4f cy %.4f baseline %.5f m; frame 1 at z = %.4f m\n", s.intrinsics[0].fx,
              s.intrinsics[0].cx, s.intrinsics[0].cy, s.baseline, T_wc1.translation().z());
  // Depth from the shipped block-matching disparity (uint8 px, 0 = none): z = fx * b / d.
  const cv::Mat disp = cv::imread(src + "/disparity.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(disp.type(), CV_8UC1);
  Sequence w = s;
  const double fb = s.intrinsics[0].fx * s.baseline;
  w.load_depth = [disp, fb](int) {
    ImageF32 d(disp.cols, disp.rows, 1);
    // Disparities below 5 px (> 77 m) and the right border band of the matcher are unreliable.
    for (int y = 0; y < disp.rows; ++y)
      for (int x = 0; x < disp.cols - 64; ++x) {
        const int v = disp.at<uint8_t>(y, x);
        d.at(y, x) = v >= 5 ? float(fb / v) : 0.f;
      }
    return d;
  };
  const auto e = testing::PhotometricWarp(w, 0, 1);
  std::printf("kitti00 0->1 with disparity.png depth + gt pose: photometric error %.2f vs identity %.2f (%lld px)\n",
              e.warp, e.identity, (long long)e.pixels);
  EXPECT_GT(e.pixels, 100000);
  EXPECT_LT(e.warp, 0.7 * e.identity);
  // The same depth warps the left image onto the right one (baseline sign and size).
  Sequence st = w;
  st.load_left = [s](int i) { return i == 1 ? s.Right(0) : s.Left(0); };
  Eigen::Isometry3d T_rl = Eigen::Isometry3d::Identity();
  T_rl.translation() = Eigen::Vector3d(-s.baseline, 0, 0);
  st.gt_poses[1] = geo::PoseToVec7(T_rl * geo::PoseFromVec7(s.gt_poses[0]));
  const auto es = testing::PhotometricWarp(st, 0, 1);
  std::printf("kitti00 stereo left->right with disparity.png: %.2f vs identity %.2f\n", es.warp, es.identity);
  EXPECT_LT(es.warp, 0.7 * es.identity);
  EXPECT_THROW(s.Right(1), IoError);  // only frame 0 has a right image in the sample
}

// ---- EuRoC V1_01 -------------------------------------------------------------------------------------------

struct TumPose {
  double t;
  Eigen::Isometry3d T;
};
std::vector<TumPose> ReadTumTrajectory(const std::string& path) {
  std::vector<TumPose> out;
  for (const auto& l : ReadLines(path)) {
    if (l.empty() || l[0] == '#') continue;
    std::istringstream in(l);
    double t;
    geo::Pose7 v;
    in >> t;
    for (auto& x : v) in >> x;
    out.push_back({t, geo::PoseFromVec7(v)});
  }
  return out;
}

// mav0 with the cameras linked and state_groundtruth_estimate0/data.csv written from groundtruth_body_tum.txt
// (q converted to EuRoC's w-first order).
std::string EurocLayout(const std::string& src, const std::string& root) {
  const std::string m = root + "/V1_01_easy/mav0";
  MakeDirs(m + "/state_groundtruth_estimate0");
  for (const char* c : {"cam0", "cam1"}) Link(src + "/mav0/" + c, m + "/" + c);
  std::ofstream f(m + "/state_groundtruth_estimate0/data.csv");
  f << "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n";
  for (const auto& p : ReadTumTrajectory(src + "/groundtruth_body_tum.txt")) {
    const Eigen::Quaterniond q(p.T.rotation());
    f << std::setprecision(19) << (long long)std::llround(p.t * 1e9) << std::setprecision(10) << ","
      << p.T.translation().x() << "," << p.T.translation().y() << "," << p.T.translation().z() << "," << q.w() << ","
      << q.x() << "," << q.y() << "," << q.z() << "\n";
  }
  return root + "/V1_01_easy";
}

// Mean |dy| of the cross-checked ORB matches between left and right that are inliers of a RANSAC fundamental
// matrix (1 px): the inlier test assumes no epipolar direction, so horizontal rows are not presupposed.
double MeanAbsDy(const cv::Mat& l, const cv::Mat& r, int* n, double* median) {
  auto orb = cv::ORB::create(2000);
  std::vector<cv::KeyPoint> kl, kr;
  cv::Mat dl, dr;
  orb->detectAndCompute(l, cv::noArray(), kl, dl);
  orb->detectAndCompute(r, cv::noArray(), kr, dr);
  cv::BFMatcher bf(cv::NORM_HAMMING, true);
  std::vector<cv::DMatch> m;
  bf.match(dl, dr, m);
  std::vector<cv::Point2f> pl, pr;
  for (const auto& x : m)
    if (x.distance <= 50) {
      pl.push_back(kl[size_t(x.queryIdx)].pt);
      pr.push_back(kr[size_t(x.trainIdx)].pt);
    }
  std::vector<uchar> inl;
  cv::findFundamentalMat(pl, pr, cv::FM_RANSAC, 1.0, 0.999, inl);
  std::vector<double> dy;
  for (size_t k = 0; k < pl.size(); ++k)
    if (k < inl.size() && inl[k]) dy.push_back(std::abs(double(pl[k].y - pr[k].y)));
  *n = int(dy.size());
  if (dy.empty()) return 1e9;
  double sum = 0;
  for (double v : dy) sum += v;
  std::nth_element(dy.begin(), dy.begin() + long(dy.size() / 2), dy.end());
  *median = dy[dy.size() / 2];
  return sum / double(dy.size());
}

TEST(RealData, EurocV101RectificationAndBodyToCamera) {
  D3FLOW_REQUIRE_SHARED_DATA("euroc_v101_first12");
  const std::string src = shared_data::Path("euroc_v101_first12");
  ScratchDir dir("euroc_v101");
  const std::string seq = EurocLayout(src, dir.path);
  const Sequence s = ReadEuroc(seq);
  ASSERT_EQ(s.num_frames, 12);
  EXPECT_EQ(s.name, "V1_01_easy");
  EXPECT_TRUE(s.has_gt_poses());
  // Rectified calibration vs ORB-SLAM2's Stereo_EuRoC.yaml (also stereoRectify, alpha 0): fx 435.2047, bf 47.906.
  std::printf("euroc rectified K %.4f %.4f %.4f %.4f, baseline %.5f m (ORB-SLAM2 yaml: 435.2047 367.4517 252.2009, "
              "b %.5f)\n", s.intrinsics[0].fx, s.intrinsics[0].fy, s.intrinsics[0].cx, s.intrinsics[0].cy, s.baseline,
              47.90639384423901 / 435.2046959714599);
  EXPECT_NEAR(s.baseline, 47.90639384423901 / 435.2046959714599, 2e-4);
  EXPECT_NEAR(s.intrinsics[0].fx, 435.2047, 0.02 * 435.2047);
  // Rows align after rectification; they do not before.
  int n_rect = 0, n_raw = 0;
  double med_rect = 0, med_raw = 0;
  const double dy_rect = MeanAbsDy(Grey(s.Left(0)), Grey(s.Right(0)), &n_rect, &med_rect);
  EurocOptions raw;
  raw.rectify = false;
  const Sequence r = ReadEuroc(seq, "", raw);
  const double dy_raw = MeanAbsDy(Grey(r.Left(0)), Grey(r.Right(0)), &n_raw, &med_raw);
  std::printf("euroc frame 0 ORB matches (RANSAC-F inliers): rectified mean |dy| %.3f px, median %.3f (%d), raw "
              "mean %.3f px, median %.3f (%d)\n", dy_rect, med_rect, n_rect, dy_raw, med_raw, n_raw);
  EXPECT_GT(n_rect, 100);
  EXPECT_LT(dy_rect, 0.6);
  EXPECT_GT(dy_raw, 2 * dy_rect);
  // Body-to-camera: camera centre = p_WB + R_WB t_BS (rectification rotates, never moves, the camera), camera
  // rotation = R_WB R_BS up to the small rectifying rotation; the body rotation alone is ~90 degrees away.
  const EurocCamera cam0 = ReadEurocSensorYaml(src + "/mav0/cam0/sensor.yaml");
  Eigen::Isometry3d T_BS = Eigen::Isometry3d::Identity();
  for (int a = 0; a < 3; ++a) {
    T_BS.translation()(a) = cam0.T_BS[size_t(a * 4 + 3)];
    for (int b = 0; b < 3; ++b) T_BS.linear()(a, b) = cam0.T_BS[size_t(a * 4 + b)];
  }
  const auto body = ReadTumTrajectory(src + "/groundtruth_body_tum.txt");
  double max_dc = 0, max_rot = 0, min_body_rot = 180, offset = 0;
  for (int i = 0; i < s.num_frames; ++i) {
    size_t k = 0;
    for (size_t j = 0; j < body.size(); ++j)
      if (std::abs(body[j].t - s.timestamps[size_t(i)]) < std::abs(body[k].t - s.timestamps[size_t(i)])) k = j;
    ASSERT_LT(std::abs(body[k].t - s.timestamps[size_t(i)]), 1e-4);
    const Eigen::Isometry3d T_wc = geo::PoseFromVec7(s.gt_poses[size_t(i)]).inverse();
    const Eigen::Vector3d c = body[k].T.translation() + body[k].T.rotation() * T_BS.translation();
    max_dc = std::max(max_dc, (T_wc.translation() - c).norm());
    offset = (T_wc.translation() - body[k].T.translation()).norm();
    max_rot = std::max(max_rot, geo::RotationAngleDeg((body[k].T.rotation() * T_BS.rotation()).transpose() * T_wc.rotation()));
    min_body_rot = std::min(min_body_rot, geo::RotationAngleDeg(body[k].T.rotation().transpose() * T_wc.rotation()));
  }
  std::printf("euroc body->camera: max |c - (p_WB + R_WB t_BS)| %.2e m, camera-body offset %.4f m, rotation vs "
              "R_WB R_BS <= %.3f deg (rectification), vs R_WB >= %.1f deg\n", max_dc, offset, max_rot, min_body_rot);
  EXPECT_LT(max_dc, 1e-5);
  EXPECT_GT(offset, 0.05);
  EXPECT_LT(max_rot, 1.5);
  EXPECT_GT(min_body_rot, 45);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
