// Tests of trajectory IO: TUM / KITTI / EuRoC csv / TartanAir reading and writing, axes, error messages.
#include "evaluator/trajectory.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>

#include "common/error.h"
#include "tests/evaluator/test_data.h"

namespace d3flow {
namespace eval {
namespace {

using testing::WriteTempFile;

Trajectory MakeTrajectory(int n) {
  Trajectory t;
  for (int i = 0; i < n; ++i) {
    const Eigen::Quaterniond q(Eigen::AngleAxisd(0.3 * i, Eigen::Vector3d(1, 2, 3).normalized()));
    Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
    pose.block<3, 3>(0, 0) = q.toRotationMatrix();
    pose.block<3, 1>(0, 3) = Eigen::Vector3d(0.5 * i, -0.25 * i, 1.0 + i);
    t.timestamps.push_back(1305031102.0 + 0.05 * i);
    t.poses.push_back(pose);
  }
  return t;
}

void ExpectSamePoses(const Trajectory& a, const Trajectory& b, double tol) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_LT((a.poses[i] - b.poses[i]).norm(), tol) << "pose " << i;
}

TEST(TrajectoryIo, TumRoundTrip) {
  const Trajectory t = MakeTrajectory(5);
  const std::string path = WriteTempFile("rt.tum", "");
  WriteTrajectory(path, t, TrajectoryFormat::kTum);
  const Trajectory r = ReadTrajectory(path, TrajectoryFormat::kTum);
  ExpectSamePoses(t, r, 1e-8);
  for (size_t i = 0; i < t.size(); ++i) EXPECT_NEAR(r.timestamps[i], t.timestamps[i], 1e-6);
  EXPECT_TRUE(r.has_timestamps);
}

TEST(TrajectoryIo, KittiRoundTripKeepsIndexTimestamps) {
  const Trajectory t = MakeTrajectory(4);
  const std::string path = WriteTempFile("rt.kitti", "");
  WriteTrajectory(path, t, TrajectoryFormat::kKitti);
  const Trajectory r = ReadTrajectory(path, TrajectoryFormat::kKitti);
  ExpectSamePoses(t, r, 1e-8);
  EXPECT_FALSE(r.has_timestamps);
  EXPECT_EQ(r.timestamps[3], 3.0);
}

TEST(TrajectoryIo, TumSkipsCommentsAndNormalisesQuaternions) {
  const std::string path = WriteTempFile("c.tum",
                                         "# timestamp tx ty tz qx qy qz qw\n\n"
                                         "1.0 1 2 3 0 0 0 2\n"
                                         "  # indented comment\n"
                                         "2.0 4 5 6 0 0 0.7071067811865476 0.7071067811865476\n");
  const Trajectory r = ReadTrajectory(path, TrajectoryFormat::kTum);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_LT((r.poses[0].block<3, 3>(0, 0) - Eigen::Matrix3d::Identity()).norm(), 1e-15);
  EXPECT_NEAR(r.poses[1](0, 1), -1.0, 1e-12);  // 90 deg about z
  EXPECT_EQ(r.Position(1), Eigen::Vector3d(4, 5, 6));
}

TEST(TrajectoryIo, EurocCsvIsWFirstAndNanoseconds) {
  // ns, p(3), q_wxyz(4), velocity(3), biases(6): a 90 deg rotation about x.
  const double c = std::sqrt(0.5);
  char buf[512];
  std::snprintf(buf, sizeof(buf),
                "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n"
                "1403715273262142976,0.878612,2.142470,0.947262,%.17g,%.17g,0,0,0.0,0,0,0,0,0,0,0,0\n",
                c, c);
  const Trajectory r = ReadTrajectory(WriteTempFile("gt.csv", buf), TrajectoryFormat::kEuroc);
  ASSERT_EQ(r.size(), 1u);
  EXPECT_NEAR(r.timestamps[0], 1403715273.262142976, 1e-6);
  const Eigen::Matrix3d want = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitX()).toRotationMatrix();
  EXPECT_LT((r.poses[0].block<3, 3>(0, 0) - want).norm(), 1e-12);
  EXPECT_NEAR(r.Position(0).y(), 2.142470, 1e-12);
  // And back: the writer puts w first again.
  const std::string out = WriteTempFile("gt_out.csv", "");
  WriteTrajectory(out, r, TrajectoryFormat::kEuroc);
  ExpectSamePoses(ReadTrajectory(out, TrajectoryFormat::kEuroc), r, 1e-8);
}

TEST(TrajectoryIo, TartanAirNedIsConvertedToOpenCvAxes) {
  // NED: x forward, y right, z down. Moving 1 m forward and turning 90 deg right (about +z down) ...
  const double c = std::sqrt(0.5);
  char buf[256];
  std::snprintf(buf, sizeof(buf), "1 2 3 0 0 %.17g %.17g\n", c, c);
  const Trajectory r = ReadTrajectory(WriteTempFile("pose_left.txt", buf), TrajectoryFormat::kTartanAir);
  ASSERT_EQ(r.size(), 1u);
  // ... is, in OpenCV axes (x right, y down, z forward), translation (2, 3, 1) and a rotation about +y.
  EXPECT_LT((r.Position(0) - Eigen::Vector3d(2, 3, 1)).norm(), 1e-12);
  const Eigen::Matrix3d want = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitY()).toRotationMatrix();
  EXPECT_LT((r.poses[0].block<3, 3>(0, 0) - want).norm(), 1e-12);
  EXPECT_FALSE(r.has_timestamps);
  const std::string out = WriteTempFile("pose_left_out.txt", "");
  WriteTrajectory(out, r, TrajectoryFormat::kTartanAir);
  ExpectSamePoses(ReadTrajectory(out, TrajectoryFormat::kTartanAir), r, 1e-8);
  EXPECT_LT((OpenCvToNed(NedToOpenCv(r.poses[0])) - r.poses[0]).norm(), 1e-15);
}

TEST(TrajectoryIo, ErrorsNameFileAndLine) {
  const std::string path = WriteTempFile("bad.tum", "# header\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n");
  try {
    ReadTrajectory(path, TrajectoryFormat::kTum);
    FAIL() << "7 values must be rejected";
  } catch (const InvalidArgument& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path + ":3"), std::string::npos) << msg;
    EXPECT_NE(msg.find("expected 8"), std::string::npos) << msg;
  }
  const std::string word = WriteTempFile("word.kitti", "1 0 0 0 0 1 0 0 0 0 1 x\n");
  try {
    ReadTrajectory(word, TrajectoryFormat::kKitti);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find(word + ":1: 'x' is not a number"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ReadTrajectory(WriteTempFile("zero.tum", "1 0 0 0 0 0 0 0\n"), TrajectoryFormat::kTum),
               InvalidArgument);
  EXPECT_THROW(ReadTrajectory(WriteTempFile("empty.tum", "# nothing\n"), TrajectoryFormat::kTum), InvalidArgument);
  EXPECT_THROW(ReadTrajectory("/nonexistent/d3flow/traj.txt", TrajectoryFormat::kTum), IoError);
  EXPECT_THROW(ParseTrajectoryFormat("bag"), InvalidArgument);
}

TEST(TrajectoryIo, ReadsTheSharedEvoFiles) {
  D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo");
  const std::string dir = testing::TrajectoriesDir();
  EXPECT_EQ(ReadTrajectory(dir + "/KITTI_00_gt.txt", TrajectoryFormat::kKitti).size(), 4541u);
  EXPECT_EQ(ReadTrajectory(dir + "/freiburg1_xyz-rgbdslam.txt", TrajectoryFormat::kTum).size(), 788u);
  EXPECT_EQ(ReadTrajectory(dir + "/fr2_desk_groundtruth.txt", TrajectoryFormat::kTum).size(), 20957u);
}

TEST(TrajectoryFormatDetection, TellsTheSharedRealFilesByContent) {
  D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo", "kitti00_first6", "real/kitti_seq1", "real/tum_fr1_rpy",
                             "euroc_v101_first12");
  const std::string data = testing::SharedDataDir(), evo = testing::TrajectoriesDir();
  const std::pair<std::string, TrajectoryFormat> cases[] = {
      {evo + "/KITTI_00_gt.txt", TrajectoryFormat::kKitti},
      {evo + "/KITTI_00_ORB.txt", TrajectoryFormat::kKitti},
      {evo + "/KITTI_00_SPTAM.txt", TrajectoryFormat::kKitti},
      {evo + "/fr2_desk_groundtruth.txt", TrajectoryFormat::kTum},      // '#' header lines
      {evo + "/fr2_desk_ORB.txt", TrajectoryFormat::kTum},
      {evo + "/freiburg1_xyz-groundtruth.txt", TrajectoryFormat::kTum},
      {evo + "/freiburg1_xyz-rgbdslam.txt", TrajectoryFormat::kTum},
      {data + "/kitti00_first6/KITTI_00_gt_first6_from_evo.txt", TrajectoryFormat::kKitti},
      {data + "/real/kitti_seq1/poses.txt", TrajectoryFormat::kKitti},
      {data + "/real/tum_fr1_rpy/groundtruth.txt", TrajectoryFormat::kTum},
      {data + "/euroc_v101_first12/groundtruth_body_tum.txt", TrajectoryFormat::kTum},
  };
  for (const auto& [path, want] : cases) {
    std::string why;
    EXPECT_EQ(DetectTrajectoryFormat(path, &why), want) << path;
    EXPECT_FALSE(why.empty());
    EXPECT_GT(ReadTrajectory(path, DetectTrajectoryFormat(path)).size(), 0u) << path;
  }
  // EuRoC's image list (timestamp, file name) is not a trajectory: the error names the file and line.
  const std::string cam = data + "/euroc_v101_first12/mav0/cam0/data.csv";
  try {
    DetectTrajectoryFormat(cam);
    ADD_FAILURE() << "image list accepted as a trajectory";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find(cam + ":2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--gt-format"), std::string::npos) << e.what();
  }
}

TEST(TrajectoryFormatDetection, EurocGroundTruthCsvAndTartanAirPoseFiles) {
  D3FLOW_REQUIRE_SHARED_DATA("euroc_v101_first12/groundtruth_body_tum.txt");
  // The EuRoC V1_01 body poses of the shared sample, written the way the dataset's
  // mav0/state_groundtruth_estimate0/data.csv is: its header, ns timestamps, p, q (w first), then velocity and
  // biases (17 columns). Built here field by field from the TUM file, not with WriteTrajectory.
  const std::string tum = testing::SharedDataDir() + "/euroc_v101_first12/groundtruth_body_tum.txt";
  const Trajectory body = ReadTrajectory(tum, TrajectoryFormat::kTum);
  std::ifstream in(tum);
  std::string csv =
      "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
      "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
      "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n";
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream f(line);
    std::string t, x, y, z, qx, qy, qz, qw;
    f >> t >> x >> y >> z >> qx >> qy >> qz >> qw;
    const std::string ns = t.substr(0, t.find('.')) + (t.substr(t.find('.') + 1) + "000000000").substr(0, 9);
    csv += ns + "," + x + "," + y + "," + z + "," + qw + "," + qx + "," + qy + "," + qz +
           ",0.01,-0.02,0.0,-0.002,0.021,0.076,-0.012,0.1,0.09\n";
  }
  const std::string path = WriteTempFile("state_groundtruth_estimate0.csv", csv);
  std::string why;
  ASSERT_EQ(DetectTrajectoryFormat(path, &why), TrajectoryFormat::kEuroc) << why;
  const Trajectory e = ReadTrajectory(path, TrajectoryFormat::kEuroc);
  ExpectSamePoses(e, body, 1e-12);
  for (size_t i = 0; i < e.size(); ++i) EXPECT_NEAR(e.timestamps[i], body.timestamps[i], 1e-6);
  // TartanAir pose_left.txt (7 numbers, NED) and our own writers' output are told apart from TUM and KITTI.
  const Trajectory t = MakeTrajectory(6);
  const std::string ta = WriteTempFile("pose_left.txt", ""), tu = WriteTempFile("w.tum", ""),
                    ki = WriteTempFile("w.kitti", ""), eu = WriteTempFile("w.csv", "");
  WriteTrajectory(ta, t, TrajectoryFormat::kTartanAir);
  WriteTrajectory(tu, t, TrajectoryFormat::kTum);
  WriteTrajectory(ki, t, TrajectoryFormat::kKitti);
  WriteTrajectory(eu, t, TrajectoryFormat::kEuroc);
  EXPECT_EQ(DetectTrajectoryFormat(ta), TrajectoryFormat::kTartanAir);
  EXPECT_EQ(DetectTrajectoryFormat(tu), TrajectoryFormat::kTum);
  EXPECT_EQ(DetectTrajectoryFormat(ki), TrajectoryFormat::kKitti);
  EXPECT_EQ(DetectTrajectoryFormat(eu), TrajectoryFormat::kEuroc);
  // Mixed or unknown layouts, empty files and missing files.
  EXPECT_THROW(DetectTrajectoryFormat(WriteTempFile("mixed.txt", "1 0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n")),
               InvalidArgument);
  EXPECT_THROW(DetectTrajectoryFormat(WriteTempFile("five.txt", "1 2 3 4 5\n")), InvalidArgument);
  EXPECT_THROW(DetectTrajectoryFormat(WriteTempFile("none.txt", "# only a comment\n")), InvalidArgument);
  EXPECT_THROW(DetectTrajectoryFormat("/nonexistent/d3flow/traj.txt"), IoError);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
