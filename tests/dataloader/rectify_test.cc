// dataloader/rectify.h (stereo rectification without OpenCV) on the EuRoC V1_01 calibration:
//  * without OpenCV: rectified epipolar lines are horizontal (3D points through both rectified cameras land on
//    the same row), P2's baseline agrees with the rectified second camera, undistort(distort(x)) = x, the maps
//    invert the rectification, and the reader gives EuRoC stereo with ORB-SLAM2's rectified calibration;
//  * with OpenCV (the independent reference): R1, R2, P1, P2, Q against cv::stereoRectify (alpha 0, 1, -1), the
//    undistorted points against cv::undistortPoints, the maps against cv::initUndistortRectifyMap and the
//    remapped EuRoC frames against cv::remap.
// The calibration comes from ../shared/data/euroc_v101_first12 (D3FLOW_SHARED_DATA) when present, else the same
// numbers written here.
#include "dataloader/rectify.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>
#endif

#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>

#include "dataloader/file_util.h"
#include "dataloader/image_io.h"
#include "dataloader/readers.h"
#include "tests/shared_data.h"

namespace d3flow {
namespace data {
namespace {

std::string EurocDir() { return shared_data::Path("euroc_v101_first12"); }

struct StereoCalib {
  Intrinsics K0, K1;
  RadTan D0{}, D1{};
  int W = 752, H = 480;
  Eigen::Matrix3d R;  // X1 = R X0 + T
  Eigen::Vector3d T;
  bool from_files = false;
};

Eigen::Isometry3d RowMajor(const std::array<double, 16>& m) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T.linear()(r, c) = m[size_t(r * 4 + c)];
    T.translation()(r) = m[size_t(r * 4 + 3)];
  }
  return T;
}

StereoCalib Euroc() {
  StereoCalib s;
  std::array<double, 16> bs0{}, bs1{};
  const std::string dir = EurocDir() + "/mav0";
  if (IsFile(dir + "/cam0/sensor.yaml") && IsFile(dir + "/cam1/sensor.yaml")) {
    const EurocCamera c0 = ReadEurocSensorYaml(dir + "/cam0/sensor.yaml");
    const EurocCamera c1 = ReadEurocSensorYaml(dir + "/cam1/sensor.yaml");
    s.K0 = c0.calib.K;
    s.K1 = c1.calib.K;
    s.D0 = c0.calib.dist;
    s.D1 = c1.calib.dist;
    s.W = c0.calib.width;
    s.H = c0.calib.height;
    bs0 = c0.T_BS;
    bs1 = c1.T_BS;
    s.from_files = true;
  } else {  // V1_01 cam0 / cam1 sensor.yaml
    s.K0 = {458.654, 457.296, 367.215, 248.375};
    s.K1 = {457.587, 456.134, 379.999, 255.238};
    s.D0 = {-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0};
    s.D1 = {-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05, 0};
    bs0 = {0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
           0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
           -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949, 0, 0, 0, 1};
    bs1 = {0.0125552670891, -0.999755099723, 0.0182237714554, -0.0198435579556,
           0.999598781151, 0.0130119051815, 0.0251588363115, 0.0453689425024,
           -0.0253898008918, 0.0179005838253, 0.999517347078, 0.00786212447038, 0, 0, 0, 1};
  }
  const Eigen::Isometry3d T_c1c0 = RowMajor(bs1).inverse() * RowMajor(bs0);
  s.R = T_c1c0.linear();
  s.T = T_c1c0.translation();
  return s;
}

Eigen::Vector2d Project(const Eigen::Matrix<double, 3, 4>& P, const Eigen::Vector3d& X) {
  const Eigen::Vector3d x = P.leftCols<3>() * X + P.col(3);
  return x.head<2>() / x(2);
}

TEST(Rectify, EpipolarLinesAreHorizontal) {
  const StereoCalib c = Euroc();
  for (const double alpha : {0.0, 1.0, -1.0}) {
    const StereoRectification r = StereoRectify(c.K0, c.D0, c.K1, c.D1, c.W, c.H, c.R, c.T, alpha);
    EXPECT_LT((r.R1 * r.R1.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_LT((r.R2 * r.R2.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
    EXPECT_NEAR(r.R1.determinant(), 1.0, 1e-12);
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> xy(-3, 3), z(0.5, 20);
    double worst_dy = 0, worst_p2 = 0;
    for (int i = 0; i < 1000; ++i) {
      const Eigen::Vector3d X0(xy(rng), xy(rng), z(rng));
      const Eigen::Vector3d X1 = c.R * X0 + c.T;
      Eigen::Matrix<double, 3, 4> Knew = r.P2;
      Knew.col(3).setZero();
      const Eigen::Vector2d a = Project(r.P1, r.R1 * X0);   // rectified first camera
      const Eigen::Vector2d b = Project(Knew, r.R2 * X1);   // rectified second camera, its own frame
      const Eigen::Vector2d b2 = Project(r.P2, r.R1 * X0);  // P2 acting on the first camera's rectified frame
      worst_dy = std::max(worst_dy, std::abs(a(1) - b(1)));
      worst_p2 = std::max(worst_p2, (b - b2).norm());
      EXPECT_GT(a(0) - b(0), 0) << "disparity of a point in front must be positive";
    }
    std::printf("alpha %4.1f: f %.6f, c1 (%.6f, %.6f), c2 (%.6f, %.6f), baseline %.6f m; max |y1 - y2| %.3g px, max "
                "|P2 X - K R2 X1| %.3g px\n", alpha, r.P1(0, 0), r.P1(0, 2), r.P1(1, 2), r.P2(0, 2), r.P2(1, 2),
                -r.P2(0, 3) / r.P2(0, 0), worst_dy, worst_p2);
    EXPECT_LT(worst_dy, 1e-6);
    EXPECT_LT(worst_p2, 1e-6);
    EXPECT_DOUBLE_EQ(r.P1(0, 2), r.P2(0, 2));  // CALIB_ZERO_DISPARITY
    EXPECT_DOUBLE_EQ(r.P1(1, 2), r.P2(1, 2));
    EXPECT_NEAR(-r.P2(0, 3) / r.P2(0, 0), c.T.norm(), 1e-12);  // rectification rotates, never scales
  }
}

TEST(Rectify, UndistortInvertsDistort) {
  const StereoCalib c = Euroc();
  double worst = 0, worst5 = 0;
  for (int v = 0; v <= c.H; v += 16)
    for (int u = 0; u <= c.W; u += 16) {  // undistorted points over the image (and a little beyond)
      const Eigen::Vector2d x((u - c.K0.cx) / c.K0.fx, (v - c.K0.cy) / c.K0.fy);
      const Eigen::Vector2d xd = DistortRadTan(c.D0, x);
      worst = std::max(worst, (UndistortRadTan(c.D0, xd, 100) - x).norm() * c.K0.fx);
      worst5 = std::max(worst5, (UndistortRadTan(c.D0, xd) - x).norm() * c.K0.fx);
    }
  std::printf("undistort(distort(x)) - x: max %.3g px with 100 iterations, %.3g px with OpenCV's 5\n", worst, worst5);
  EXPECT_LT(worst, 1e-9);
  // Rodrigues both ways.
  const Eigen::Vector3d w(0.01, -0.2, 0.05);
  EXPECT_LT((RotationToRodrigues(RodriguesToRotation(w)) - w).norm(), 1e-14);
  EXPECT_LT((RodriguesToRotation(w) - Eigen::Matrix3d(Eigen::AngleAxisd(w.norm(), w.normalized()))).norm(), 1e-14);
}

// The map of each rectified pixel is the raw pixel that rectifies onto it.
TEST(Rectify, MapsInvertTheRectification) {
  const StereoCalib c = Euroc();
  const StereoRectification r = StereoRectify(c.K0, c.D0, c.K1, c.D1, c.W, c.H, c.R, c.T, 0);
  for (int k = 0; k < 2; ++k) {
    const Intrinsics& K = k == 0 ? c.K0 : c.K1;
    const RadTan& D = k == 0 ? c.D0 : c.D1;
    const Eigen::Matrix3d& R = k == 0 ? r.R1 : r.R2;
    const Eigen::Matrix3d P = (k == 0 ? r.P1 : r.P2).leftCols<3>();
    const RemapTable m = UndistortRectifyMap(K, D, R, P, c.W, c.H);
    double worst = 0;
    for (int v = 0; v < c.H; v += 7)
      for (int u = 0; u < c.W; u += 7) {
        const size_t o = size_t(v) * size_t(c.W) + size_t(u);
        const Eigen::Vector2d xn = UndistortRadTan(D, {(m.x[o] - K.cx) / K.fx, (m.y[o] - K.cy) / K.fy}, 100);
        const Eigen::Vector3d p = P * (R * Eigen::Vector3d(xn(0), xn(1), 1));
        worst = std::max(worst, (p.head<2>() / p(2) - Eigen::Vector2d(u, v)).norm());
      }
    std::printf("camera %d: map -> undistort -> rectify, max distance to the pixel %.3g px\n", k, worst);
    EXPECT_LT(worst, 1e-3);  // float maps: ~3e-5 px per coordinate at 750 px
  }
}

// EuRoC stereo in any build (what the GPU build, without OpenCV, now reads too): the rectified calibration the
// OpenCV build gives (docs/datasets.md: K 436.2346 436.2346 364.4412 256.9517, baseline 0.11008 m = ORB-SLAM2's
// Stereo_EuRoC.yaml 47.906 / 435.205), the right images load.
TEST(Rectify, EurocReaderGivesStereo) {
  D3FLOW_REQUIRE_SHARED_DATA("euroc_v101_first12/mav0/cam0/data.csv");
  const Sequence s = ReadEuroc(EurocDir());
  std::printf("ReadEuroc (%s): K %.6f %.6f %.6f %.6f, baseline %.8f m\n", ImageCodecName(), s.intrinsics[0].fx,
              s.intrinsics[0].fy, s.intrinsics[0].cx, s.intrinsics[0].cy, s.baseline);
  EXPECT_NEAR(s.intrinsics[0].fx, 436.2346, 1e-4);
  EXPECT_NEAR(s.intrinsics[0].fy, 436.2346, 1e-4);
  EXPECT_NEAR(s.intrinsics[0].cx, 364.4412, 1e-4);
  EXPECT_NEAR(s.intrinsics[0].cy, 256.9517, 1e-4);
  EXPECT_NEAR(s.baseline, 47.90639384423901 / 435.2046959714599, 1e-4);
  const ImageU8 left = s.Left(0), right = s.Right(0);
  EXPECT_EQ(right.width, 752);
  EXPECT_EQ(right.height, 480);
  EXPECT_EQ(left.channels, 3);
}

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
cv::Mat CvK(const Intrinsics& K) { return (cv::Mat_<double>(3, 3) << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1); }
cv::Mat CvD(const RadTan& d) { return (cv::Mat_<double>(1, 5) << d[0], d[1], d[2], d[3], d[4]); }

template <typename M>
double MaxDiff(const M& ours, const cv::Mat& cv_m) {
  Eigen::MatrixXd e;
  cv::cv2eigen(cv_m, e);
  return (ours - e).cwiseAbs().maxCoeff();
}

TEST(RectifyVsOpenCV, StereoRectifyMatches) {
  const StereoCalib c = Euroc();
  cv::Mat R, T;
  cv::eigen2cv(c.R, R);
  cv::eigen2cv(c.T, T);
  for (const double alpha : {0.0, 1.0, -1.0, 0.5}) {
    cv::Mat R1, R2, P1, P2, Q;
    cv::stereoRectify(CvK(c.K0), CvD(c.D0), CvK(c.K1), CvD(c.D1), cv::Size(c.W, c.H), R, T, R1, R2, P1, P2, Q,
                      cv::CALIB_ZERO_DISPARITY, alpha, cv::Size(c.W, c.H));
    const StereoRectification r = StereoRectify(c.K0, c.D0, c.K1, c.D1, c.W, c.H, c.R, c.T, alpha);
    const double dR = std::max(MaxDiff(r.R1, R1), MaxDiff(r.R2, R2));
    const double dP = std::max(MaxDiff(r.P1, P1), MaxDiff(r.P2, P2)), dQ = MaxDiff(r.Q, Q);
    std::printf("alpha %4.1f vs cv::stereoRectify: max |dR| %.3g, max |dP| %.3g px, max |dQ| %.3g (f %.10f vs "
                "%.10f)\n", alpha, dR, dP, dQ, r.P1(0, 0), P1.at<double>(0, 0));
    // The principal points differ below a float ulp (OpenCV averages the corners in float): 8.8e-6 px measured.
    EXPECT_LT(dR, 1e-13);
    EXPECT_LT(dP, 2e-5);
    EXPECT_LT(dQ, 2e-5);
  }
}

TEST(RectifyVsOpenCV, UndistortPointsMatch) {
  const StereoCalib c = Euroc();
  std::vector<cv::Point2d> pts, und;
  for (int v = 0; v <= c.H; v += 20)
    for (int u = 0; u <= c.W; u += 20) pts.emplace_back(u, v);
  cv::undistortPoints(pts, und, CvK(c.K0), CvD(c.D0));
  double worst = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const Eigen::Vector2d ours = UndistortRadTan(
        c.D0, {(pts[i].x - c.K0.cx) * (1. / c.K0.fx), (pts[i].y - c.K0.cy) * (1. / c.K0.fy)});
    worst = std::max(worst, std::max(std::abs(ours(0) - und[i].x), std::abs(ours(1) - und[i].y)));
  }
  std::printf("vs cv::undistortPoints (5 iterations): max difference %.3g (normalised)\n", worst);
  EXPECT_LT(worst, 1e-14);
}

// Maps vs cv::initUndistortRectifyMap, and remapped EuRoC frames vs cv::remap: with OpenCV's own maps the remap
// is bit-identical; with our maps the few pixels whose source position rounds the other way in 1/32 px differ.
TEST(RectifyVsOpenCV, MapsAndRemapMatch) {
  const StereoCalib c = Euroc();
  cv::Mat R, T;
  cv::eigen2cv(c.R, R);
  cv::eigen2cv(c.T, T);
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(CvK(c.K0), CvD(c.D0), CvK(c.K1), CvD(c.D1), cv::Size(c.W, c.H), R, T, R1, R2, P1, P2, Q,
                    cv::CALIB_ZERO_DISPARITY, 0, cv::Size(c.W, c.H));
  const StereoRectification r = StereoRectify(c.K0, c.D0, c.K1, c.D1, c.W, c.H, c.R, c.T, 0);
  // A real frame per camera when the sample is there, else a textured test image.
  std::vector<std::string> frames(2);
  std::ifstream list0(EurocDir() + "/mav0/cam0/data.csv"), list1(EurocDir() + "/mav0/cam1/data.csv");
  std::string line;
  for (int k = 0; k < 2; ++k) {
    std::ifstream& f = k == 0 ? list0 : list1;
    while (f && std::getline(f, line))
      if (!line.empty() && line[0] != '#') {
        frames[size_t(k)] = EurocDir() + "/mav0/cam" + std::to_string(k) + "/data/" +
                            line.substr(line.find(',') + 1, line.find_last_not_of("\r ") - line.find(','));
        break;
      }
  }
  for (int k = 0; k < 2; ++k) {
    const Intrinsics& K = k == 0 ? c.K0 : c.K1;
    const RadTan& D = k == 0 ? c.D0 : c.D1;
    cv::Mat map1, map2;
    cv::initUndistortRectifyMap(CvK(K), CvD(D), k == 0 ? R1 : R2, k == 0 ? P1 : P2, cv::Size(c.W, c.H), CV_32FC1,
                                map1, map2);
    const RemapTable ours = UndistortRectifyMap(K, D, k == 0 ? r.R1 : r.R2, (k == 0 ? r.P1 : r.P2).leftCols<3>(),
                                                c.W, c.H);
    RemapTable theirs;
    theirs.width = c.W;
    theirs.height = c.H;
    double dmap = 0;
    int map_unequal = 0;
    for (int v = 0; v < c.H; ++v)
      for (int u = 0; u < c.W; ++u) {
        const size_t o = size_t(v) * size_t(c.W) + size_t(u);
        const float cx = map1.at<float>(v, u), cy = map2.at<float>(v, u);
        theirs.x.push_back(cx);
        theirs.y.push_back(cy);
        dmap = std::max(dmap, double(std::max(std::abs(ours.x[o] - cx), std::abs(ours.y[o] - cy))));
        map_unequal += ours.x[o] != cx || ours.y[o] != cy;
      }
    ImageU8 img(c.W, c.H, 1);
    if (IsFile(frames[size_t(k)])) {
      const DecodedImage d = ReadImageFile(frames[size_t(k)], ImageRead::kGrayAnyDepth, c.W, c.H);
      for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = d.u8[i];
    } else {
      for (int v = 0; v < c.H; ++v)
        for (int u = 0; u < c.W; ++u) img.at(v, u) = uint8_t((u * 7 + v * 13 + (u * v) % 31) & 255);
    }
    ImageU8 rgb(c.W, c.H, 3);
    for (size_t i = 0; i < img.data.size(); ++i)
      rgb.data[i * 3] = rgb.data[i * 3 + 1] = rgb.data[i * 3 + 2] = img.data[i];
    for (const ImageU8* in : {&img, &rgb}) {
      const int C = in->channels;
      cv::Mat src(c.H, c.W, C == 1 ? CV_8UC1 : CV_8UC3, const_cast<uint8_t*>(in->data.data())), dst;
      cv::remap(src, dst, map1, map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
      const ImageU8 a = RemapBilinear(*in, theirs), b = RemapBilinear(*in, ours);
      int same_maps_diff = 0, own_maps_diff = 0, own_max = 0;
      for (int v = 0; v < c.H; ++v)
        for (int u = 0; u < c.W; ++u)
          for (int ch = 0; ch < C; ++ch) {
            const int ref = dst.ptr<uint8_t>(v)[u * C + ch];
            same_maps_diff += a.at(v, u, ch) != ref;
            const int e = std::abs(int(b.at(v, u, ch)) - ref);
            own_maps_diff += e != 0;
            own_max = std::max(own_max, e);
          }
      const double n = double(c.W) * c.H * C;
      std::printf("camera %d (%s, %d ch): maps max |d| %.3g px (%d of %d coordinates unequal); remap with OpenCV's "
                  "maps: %d values differ; with ours: %d differ (%.4f %%), max %d grey levels\n", k,
                  IsFile(frames[size_t(k)]) ? "EuRoC frame" : "test pattern", C, dmap, map_unequal, c.W * c.H,
                  same_maps_diff, own_maps_diff, 100.0 * own_maps_diff / n, own_max);
      EXPECT_LT(dmap, 1e-4);
      EXPECT_EQ(same_maps_diff, 0);
      // Our maps differ from OpenCV's by about one float ulp, which can move a sample by one 1/32-px fixed-point
      // step in x and in y: the value moves by at most (max step between neighbours) * 2/32, plus one for
      // rounding. On the real frame (smooth) that is measured at 1 grey level; on the synthetic test pattern
      // (wrapping at 255, sharp steps) at up to 8.
      int gmax = 0;
      for (int v = 0; v + 1 < c.H; ++v)
        for (int u = 0; u + 1 < c.W; ++u)
          for (int ch = 0; ch < C; ++ch) {
            gmax = std::max(gmax, std::abs(int(in->at(v, u + 1, ch)) - int(in->at(v, u, ch))));
            gmax = std::max(gmax, std::abs(int(in->at(v + 1, u, ch)) - int(in->at(v, u, ch))));
          }
      EXPECT_LE(own_max, int(std::ceil(gmax * 2.0 / 32.0)) + 1);
      if (IsFile(frames[size_t(k)])) {
        EXPECT_LE(own_max, 1);
      }
      EXPECT_LT(own_maps_diff, 1e-3 * n);
    }
    // Nearest (depth): with OpenCV's maps identical.
    ImageF32 depth(c.W, c.H, 1);
    for (size_t i = 0; i < depth.data.size(); ++i) depth.data[i] = float(i % 997) * 0.01f;
    cv::Mat dsrc(c.H, c.W, CV_32FC1, depth.data.data()), ddst;
    cv::remap(dsrc, ddst, map1, map2, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
    const ImageF32 dn = RemapNearest(depth, theirs);
    int nearest_diff = 0;
    for (int v = 0; v < c.H; ++v)
      for (int u = 0; u < c.W; ++u) nearest_diff += dn.at(v, u) != ddst.at<float>(v, u);
    EXPECT_EQ(nearest_diff, 0);
  }
}
#endif

}  // namespace
}  // namespace data
}  // namespace d3flow
