// Real-dataset readers on synthetic fixtures written in each dataset's own layout: warping frame i into frame j
// with the reader's ground-truth pose, intrinsics and depth beats the identity warp by far (axes, pose
// direction, quaternion order, units); stereo warps check the baseline; discovery and errors name files.
#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdio>
#include <fstream>
#include <iomanip>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers.h"
#include "dataloader/synth.h"
#include "tests/dataloader/test_util.h"
#include "tests/shared_data.h"

namespace d3flow {
namespace data {
namespace {

using testing::ScratchDir;

void WriteRgb(const std::string& path, const ImageU8& im, bool grey = false) {
  cv::Mat m(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data()));
  cv::Mat out;
  cv::cvtColor(m, out, grey ? cv::COLOR_RGB2GRAY : cv::COLOR_RGB2BGR);
  ASSERT_TRUE(cv::imwrite(path, out)) << path;
}

void WriteDepthU16(const std::string& path, const ImageF32& d, double units_per_metre) {
  cv::Mat m(d.height, d.width, CV_16UC1);
  for (int y = 0; y < d.height; ++y)
    for (int x = 0; x < d.width; ++x)
      m.at<uint16_t>(y, x) = uint16_t(std::min(65534.0, std::max(0.0, std::round(d.at(y, x) * units_per_metre))));
  ASSERT_TRUE(cv::imwrite(path, m)) << path;
}

std::string Num(double v) {
  std::ostringstream s;
  s << std::setprecision(17) << v;
  return s.str();
}

SynthOptions Scene(int w, int h, int frames, uint64_t seed, double baseline) {
  SynthOptions o;
  o.width = w;
  o.height = h;
  o.num_frames = frames;
  o.seed = seed;
  o.motion_scale = 1.5;
  o.stereo = baseline > 0;
  o.baseline = baseline > 0 ? baseline : 0.25;
  return o;
}

void CheckWarp(const Sequence& s, const char* what, double ratio = 0.35) {
  ASSERT_TRUE(s.has_depth());
  ASSERT_TRUE(s.has_gt_poses());
  for (int i : {0, 1}) {
    const int j = i + 3;
    const auto e = testing::PhotometricWarp(s, i, j);
    std::printf("%s %d->%d: photometric error with gt depth+pose %.2f vs identity warp %.2f (%lld px)\n", what, i, j,
                e.warp, e.identity, (long long)e.pixels);
    EXPECT_GT(e.pixels, s.width * s.height / 4);
    EXPECT_LT(e.warp, ratio * e.identity);
    EXPECT_GT(e.identity, 5.0);
  }
}

// Left -> right of frame 0 with the reader's baseline.
void CheckStereo(const Sequence& s, const char* what, double ratio = 0.35) {
  ASSERT_TRUE(s.has_right());
  Sequence st = s;
  st.load_left = [s](int i) { return i == 1 ? s.Right(0) : s.Left(0); };
  st.gt_poses[1] = geo::PoseToVec7([&] {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = Eigen::Vector3d(-s.baseline, 0, 0);
    return T * geo::PoseFromVec7(s.gt_poses[0]);
  }());
  const auto e = testing::PhotometricWarp(st, 0, 1);
  std::printf("%s stereo left->right (baseline %.4f m): %.2f vs identity %.2f\n", what, s.baseline, e.warp, e.identity);
  EXPECT_LT(e.warp, ratio * e.identity);
}

// ---- TUM ---------------------------------------------------------------------------------------------------

TEST(RealReaders, TumWarpAndAssociation) {
  ScratchDir dir("tum_fixture");
  const std::string d = dir.path + "/rgbd_dataset_freiburg3_fixture";
  MakeDirs(d + "/rgb");
  MakeDirs(d + "/depth");
  const SynthScene sc(Scene(160, 120, 6, 21, 0));
  std::ofstream rgb(d + "/rgb.txt"), dep(d + "/depth.txt"), gt(d + "/groundtruth.txt");
  rgb << "# color images\n# file: 'fixture'\n# timestamp filename\n";
  dep << "# depth maps\n# file: 'fixture'\n# timestamp filename\n";
  gt << "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n";
  const double t0 = 1305031102.175304;
  for (int i = 0; i < 6; ++i) {
    const SynthFrame f = sc.Render(i);
    const double t = t0 + i / 30.0, td = t + 0.006;  // depth 6 ms after rgb, as in TUM's files
    const std::string rn = "rgb/" + Num(t) + ".png", dn = "depth/" + Num(td) + ".png";
    WriteRgb(d + "/" + rn, f.left);
    WriteDepthU16(d + "/" + dn, f.depth, 5000.0);
    rgb << Num(t) << " " << rn << "\n";
    dep << Num(td) << " " << dn << "\n";
    // camera -> world (T_wc) at t + 3 ms, plus a wrong pose 15 ms away that the association must not pick.
    const geo::Pose7 v = geo::PoseToVec7(sc.CameraPose(i).inverse());
    gt << Num(t + 0.003);
    for (double x : v) gt << " " << Num(x);
    gt << "\n" << Num(t + 0.0165) << " 9 9 9 0 0 0 1\n";
  }
  rgb.close();
  dep.close();
  gt.close();
  // Folder name says freiburg3: the fr3 calibration is used.
  const Sequence s3 = ReadTum(d);
  EXPECT_EQ(s3.num_frames, 6);
  EXPECT_DOUBLE_EQ(s3.intrinsics[0].fx, 535.4);
  EXPECT_DOUBLE_EQ(s3.intrinsics[0].cy, 247.6);
  // The fixture's own camera (the generator's intrinsics, no distortion) for the warp.
  TumOptions o;
  o.override_intrinsics = true;
  o.intrinsics = sc.intrinsics();
  const Sequence s = ReadTum(d, "fixture", o);
  EXPECT_EQ(s.num_frames, 6);
  EXPECT_NEAR(s.timestamps[1], t0 + 1 / 30.0, 1e-6);
  EXPECT_NEAR(s.Depth(0).at(60, 80), sc.Render(0).depth.at(60, 80), 1e-3);
  CheckWarp(s, "tum (depth/5000, T_wc -> T_cw)");
  // Without ground truth near a frame: gt_poses empty, or the frame trimmed.
  {
    std::ofstream g(d + "/groundtruth.txt");
    g << Num(t0 + 0.001) << " 0 0 0 0 0 0 1\n";
  }
  EXPECT_FALSE(ReadTum(d, "", o).has_gt_poses());
  o.trim_to_groundtruth = true;
  EXPECT_EQ(ReadTum(d, "", o).num_frames, 1);
  // A malformed line names file and line.
  {
    std::ofstream g(d + "/groundtruth.txt");
    g << "# header\n" << Num(t0) << " 0 0 0 0 0 1\n";
  }
  try {
    ReadTum(d, "", o);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("groundtruth.txt:2"), std::string::npos) << e.what();
  }
  EXPECT_EQ(FindSequences(DatasetKind::kTum, dir.path).size(), 1u);
  EXPECT_THROW(ReadTum(dir.path + "/rgbd_dataset_fixture_nocam"), IoError);
}

TEST(RealReaders, TumCalibrationMatchesOrbSlamFiles) {
  for (int fr = 1; fr <= 3; ++fr) {
    const std::string rel = "calibration/RGB-D_TUM" + std::to_string(fr) + ".yaml";
    D3FLOW_REQUIRE_SHARED_DATA(rel);
    const std::string p = shared_data::Path(rel);
    std::map<std::string, double> kv;
    for (const auto& l : ReadLines(p)) {
      const size_t c = l.find(':');
      if (l.rfind("Camera.", 0) == 0 && c != std::string::npos) kv[l.substr(7, c - 7)] = std::atof(l.c_str() + c + 1);
    }
    const CameraCalibration cal = TumCalibration(fr);
    EXPECT_DOUBLE_EQ(cal.K.fx, kv["fx"]) << p;
    EXPECT_DOUBLE_EQ(cal.K.fy, kv["fy"]) << p;
    EXPECT_DOUBLE_EQ(cal.K.cx, kv["cx"]) << p;
    EXPECT_DOUBLE_EQ(cal.K.cy, kv["cy"]) << p;
    EXPECT_DOUBLE_EQ(cal.dist[0], kv["k1"]) << p;
    EXPECT_DOUBLE_EQ(cal.dist[1], kv["k2"]) << p;
    EXPECT_DOUBLE_EQ(cal.dist[2], kv["p1"]) << p;
    EXPECT_DOUBLE_EQ(cal.dist[3], kv["p2"]) << p;
    EXPECT_DOUBLE_EQ(cal.dist[4], kv.count("k3") ? kv["k3"] : 0.0) << p;
  }
}

// ---- EuRoC -------------------------------------------------------------------------------------------------

void WriteSensorYaml(const std::string& path, const Eigen::Isometry3d& T_BS, const Intrinsics& K, int w, int h) {
  std::ofstream f(path);
  f << "%YAML:1.0\n# General sensor definitions.\nsensor_type: camera\ncomment: fixture\n\n"
    << "# Sensor extrinsics wrt. the body-frame.\nT_BS:\n  cols: 4\n  rows: 4\n  data: [";
  const Eigen::Matrix4d M = T_BS.matrix();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) f << Num(M(r, c)) << (r == 3 && c == 3 ? "]" : ", ");
    f << (r < 3 ? "\n         " : "\n");
  }
  f << "\nrate_hz: 20\nresolution: [" << w << ", " << h << "]\ncamera_model: pinhole\nintrinsics: [" << Num(K.fx)
    << ", " << Num(K.fy) << ", " << Num(K.cx) << ", " << Num(K.cy) << "] #fu, fv, cu, cv\n"
    << "distortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n";
}

TEST(RealReaders, EurocWarpStereoAndBodyToCamera) {
  ScratchDir dir("euroc_fixture");
  const std::string m = dir.path + "/V1_01_fixture/mav0";
  const double b = 0.11;
  const SynthScene sc(Scene(160, 120, 6, 33, b));
  // Body frame as EuRoC's: camera z forward is body x-ish (the real cam0 T_BS rotation); cam1 = cam0 + b along x.
  Eigen::Matrix3d R;
  R << 0.0148655429818, -0.999880929698, 0.00414029679422, 0.999557249008, 0.0149672133247, 0.025715529948,
      -0.0257744366974, 0.00375618835797, 0.999660727178;
  Eigen::Isometry3d T_BS0 = Eigen::Isometry3d::Identity();
  T_BS0.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  T_BS0.translation() = Eigen::Vector3d(-0.0216401454975, -0.064676986768, 0.00981073058949);
  Eigen::Isometry3d T_c0c1 = Eigen::Isometry3d::Identity();
  T_c0c1.translation() = Eigen::Vector3d(b, 0, 0);
  const Eigen::Isometry3d T_BS1 = T_BS0 * T_c0c1;
  for (const char* c : {"cam0", "cam1"}) MakeDirs(m + "/" + std::string(c) + "/data");
  MakeDirs(m + "/state_groundtruth_estimate0");
  WriteSensorYaml(m + "/cam0/sensor.yaml", T_BS0, sc.intrinsics(), 160, 120);
  WriteSensorYaml(m + "/cam1/sensor.yaml", T_BS1, sc.intrinsics(), 160, 120);
  std::ofstream c0(m + "/cam0/data.csv"), c1(m + "/cam1/data.csv"), gt(m + "/state_groundtruth_estimate0/data.csv");
  c0 << "#timestamp [ns],filename\n";
  c1 << "#timestamp [ns],filename\n";
  gt << "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
        "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
        "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n";
  const int64_t ns0 = 1403715273262142976;
  for (int i = 0; i < 6; ++i) {
    const SynthFrame f = sc.Render(i);
    const int64_t ns = ns0 + int64_t(i) * 50000000;
    const std::string fn = std::to_string(ns) + ".png";
    WriteRgb(m + "/cam0/data/" + fn, f.left, true);
    WriteRgb(m + "/cam1/data/" + fn, f.right, true);
    c0 << ns << "," << fn << "\n";
    c1 << ns << "," << fn << "\n";
    // Body pose T_WB = T_WC0 T_BS0^-1, two samples 5 ms either side (interpolation), q written w first.
    const Eigen::Isometry3d T_WB = sc.CameraPose(i).inverse() * T_BS0.inverse();
    const Eigen::Quaterniond q(T_WB.rotation());
    for (int64_t dt : {-5000000LL, 5000000LL}) {
      gt << ns + dt << "," << Num(T_WB.translation().x()) << "," << Num(T_WB.translation().y()) << ","
         << Num(T_WB.translation().z()) << "," << Num(q.w()) << "," << Num(q.x()) << "," << Num(q.y()) << ","
         << Num(q.z()) << ",0,0,0,0,0,0,0,0,0\n";
    }
  }
  c0.close();
  c1.close();
  gt.close();
  const Sequence s0 = ReadEuroc(dir.path + "/V1_01_fixture");
  EXPECT_EQ(s0.name, "V1_01_fixture");
  EXPECT_EQ(s0.num_frames, 6);
  EXPECT_NEAR(s0.baseline, b, 1e-9);
  EXPECT_NEAR(s0.timestamps[1] - s0.timestamps[0], 0.05, 1e-6);
  std::printf("euroc fixture rectified K: %.3f %.3f %.3f %.3f (generator %.3f %.3f %.3f %.3f)\n", s0.intrinsics[0].fx,
              s0.intrinsics[0].fy, s0.intrinsics[0].cx, s0.intrinsics[0].cy, sc.intrinsics().fx, sc.intrinsics().fy,
              sc.intrinsics().cx, sc.intrinsics().cy);
  EXPECT_NEAR(s0.intrinsics[0].fx, sc.intrinsics().fx, 1e-6);
  EXPECT_NEAR(s0.intrinsics[0].cx, sc.intrinsics().cx, 1e-6);
  Sequence s = s0;
  s.load_depth = [sc](int i) { return sc.Render(i).depth; };
  CheckWarp(s, "euroc (T_WB * T_BS, w-first q, rectified)");
  CheckStereo(s, "euroc");
  // Camera pose equals the generator's (the body-to-camera transform undone exactly).
  for (int i = 0; i < 6; ++i) {
    const Eigen::Isometry3d d = geo::PoseFromVec7(s.gt_poses[size_t(i)]) * sc.CameraPose(i).inverse();
    EXPECT_LT(d.translation().norm(), 1e-6);
    EXPECT_LT(geo::RotationAngleDeg(d.rotation()), 1e-4);
  }
  EXPECT_EQ(FindSequences(DatasetKind::kEuroc, dir.path).size(), 1u);
  // Errors name file and line.
  std::ofstream(m + "/cam1/sensor.yaml") << "T_BS:\n  data: [1, 0, 0]\n";
  try {
    ReadEuroc(dir.path + "/V1_01_fixture");
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("cam1/sensor.yaml:2"), std::string::npos) << e.what();
  }
}

// ---- KITTI -------------------------------------------------------------------------------------------------

TEST(RealReaders, KittiWarpAndStereo) {
  ScratchDir dir("kitti_fixture");
  const std::string d = dir.path + "/sequences/07";
  MakeDirs(d + "/image_0");
  MakeDirs(d + "/image_1");
  MakeDirs(dir.path + "/poses");
  const double b = 0.54;
  const SynthScene sc(Scene(192, 64, 6, 41, b));
  const Intrinsics K = sc.intrinsics();
  std::ofstream calib(d + "/calib.txt"), times(d + "/times.txt"), poses(dir.path + "/poses/07.txt");
  auto P = [&](const char* name, double tx) {
    calib << name << ": " << Num(K.fx) << " 0 " << Num(K.cx) << " " << Num(tx) << " 0 " << Num(K.fy) << " "
          << Num(K.cy) << " 0 0 0 1 0\n";
  };
  P("P0", 0);
  P("P1", -K.fx * b);
  P("P2", 0);
  P("P3", -K.fx * b);
  calib << "Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n";
  const Eigen::Isometry3d T_c0w0 = sc.CameraPose(0);
  for (int i = 0; i < 6; ++i) {
    const SynthFrame f = sc.Render(i);
    WriteRgb(d + "/image_0/" + Fmt("%06d.png", i), f.left, true);
    WriteRgb(d + "/image_1/" + Fmt("%06d.png", i), f.right, true);
    times << std::scientific << std::setprecision(6) << i * 0.1036 << "\n";
    const Eigen::Matrix4d T = (T_c0w0 * sc.CameraPose(i).inverse()).matrix();  // cam i in the frame-0 world
    for (int k = 0; k < 12; ++k) poses << (k ? " " : "") << std::scientific << std::setprecision(9) << T(k / 4, k % 4);
    poses << "\n";
  }
  calib.close();
  times.close();
  poses.close();
  const Sequence s0 = ReadKitti(d);
  EXPECT_EQ(s0.name, "07");
  EXPECT_EQ(s0.num_frames, 6);
  EXPECT_NEAR(s0.baseline, b, 1e-9);
  EXPECT_NEAR(s0.timestamps[2], 0.2072, 1e-9);
  EXPECT_DOUBLE_EQ(s0.intrinsics[0].fx, K.fx);
  Sequence s = s0;
  s.load_depth = [sc](int i) { return sc.Render(i).depth; };
  // The reader's world is frame 0's camera: re-anchor the generator's depth warp (relative poses are what count).
  CheckWarp(s, "kitti (3x4 cam->world, grey)");
  CheckStereo(s, "kitti");
  EXPECT_EQ(FindSequences(DatasetKind::kKitti, dir.path).size(), 1u);
  std::ofstream(d + "/calib.txt") << "P0: 1 2 3\n";
  try {
    ReadKitti(d);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("calib.txt:1"), std::string::npos) << e.what();
  }
}

// ---- Virtual KITTI 2 ---------------------------------------------------------------------------------------

TEST(RealReaders, Vkitti2WarpAndStereo) {
  ScratchDir dir("vkitti2_fixture");
  const std::string d = dir.path + "/Scene01/clone";
  for (const char* sub : {"frames/rgb/Camera_0", "frames/rgb/Camera_1", "frames/depth/Camera_0", "frames/depth/Camera_1"})
    MakeDirs(d + "/" + sub);
  const double b = 0.532725;
  SynthOptions so = Scene(160, 96, 6, 52, b);
  so.scene = SynthOptions::Scene::kStreet;
  const SynthScene sc(so);
  const Intrinsics K = sc.intrinsics();
  std::ofstream in(d + "/intrinsic.txt"), ex(d + "/extrinsic.txt");
  in << "frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]\n";
  ex << "frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1\n";
  for (int i = 0; i < 6; ++i) {
    const SynthFrame f = sc.Render(i);
    for (int cam = 0; cam < 2; ++cam) {
      in << i << " " << cam << " " << Num(K.fx) << " " << Num(K.fy) << " " << Num(K.cx) << " " << Num(K.cy) << "\n";
      const Eigen::Matrix4d T = (cam == 0 ? sc.CameraPose(i) : sc.RightCameraPose(i)).matrix();
      ex << i << " " << cam;
      for (int k = 0; k < 16; ++k) ex << " " << Num(T(k / 4, k % 4));
      ex << "\n";
      const std::string c = "Camera_" + std::to_string(cam);
      const ImageU8& im = cam == 0 ? f.left : f.right;
      cv::Mat mm(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), bgr;
      cv::cvtColor(mm, bgr, cv::COLOR_RGB2BGR);
      ASSERT_TRUE(cv::imwrite(d + "/frames/rgb/" + c + "/" + Fmt("rgb_%05d.jpg", i), bgr, {cv::IMWRITE_JPEG_QUALITY, 95}));
      if (cam == 0) WriteDepthU16(d + "/frames/depth/" + c + "/" + Fmt("depth_%05d.png", i), f.depth, 100.0);
    }
  }
  in.close();
  ex.close();
  const Sequence s = ReadVkitti2(d);
  EXPECT_EQ(s.name, "Scene01_clone");
  EXPECT_EQ(s.num_frames, 6);
  EXPECT_NEAR(s.baseline, b, 1e-9);
  EXPECT_NEAR(s.Depth(2).at(48, 80), sc.Render(2).depth.at(48, 80), 0.006);
  CheckWarp(s, "vkitti2 (jpg, depth cm, world->camera)");
  CheckStereo(s, "vkitti2");
  EXPECT_EQ(FindSequences(DatasetKind::kVkitti2, dir.path).size(), 1u);
  EXPECT_EQ(FindSequences(DatasetKind::kVkitti2, dir.path)[0].name, "Scene01_clone");
}

TEST(RealReaders, KindsAndMissingFolders) {
  for (const char* k : {"tum", "euroc", "kitti", "vkitti2"})
    EXPECT_EQ(DatasetKindName(ParseDatasetKind(k)), k);
  EXPECT_THROW(ParseDatasetKind("kitty"), InvalidArgument);
  EXPECT_THROW(ReadKitti("/nonexistent/d3flow"), IoError);
  EXPECT_THROW(ReadEuroc("/nonexistent/d3flow"), IoError);
  EXPECT_THROW(FindSequences(DatasetKind::kTum, "/nonexistent/d3flow"), IoError);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
