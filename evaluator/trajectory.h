// Trajectories (timestamped camera-to-world poses) and their file formats: TUM, KITTI, EuRoC csv, TartanAir.
//
// A Trajectory holds poses as 4x4 matrices T_wc (camera -> world; translation in metres). Poses are kept
// exactly as read (KITTI files' rotations are not re-orthonormalised), as evo does, so every metric matches
// evo's numbers to the last digit. Formats:
//   kTum       `t tx ty tz qx qy qz qw` per line, '#' comments; quaternion Hamilton, w last, normalised on read.
//   kKitti     12 numbers per line, the row-major 3x4 [R|t]; no timestamps (timestamps = index 0, 1, ...).
//   kEuroc     EuRoC ground-truth csv `ns, px, py, pz, qw, qx, qy, qz[, ...]` (w first!), '#' header;
//              timestamps in ns converted to seconds. This is the body (IMU) pose in the world frame.
//   kTartanAir pose_left.txt `tx ty tz qx qy qz qw`, camera in world in NED axes (x forward, y right, z down);
//              converted on read to OpenCV axes (x right, y down, z forward) by conjugation with
//              P = [[0,1,0],[0,0,1],[1,0,0]]: T_cv = P T_ned P^T (DROID's reorder [1,2,0,4,5,3,6]).
//              No timestamps (index). Written back in NED.
// Readers throw d3flow::IoError (cannot open) or d3flow::InvalidArgument naming "file:line" and the problem.
#pragma once

#include <Eigen/Core>

#include <string>
#include <vector>

#include "core/geometry/pose.h"

namespace d3flow {
namespace eval {

enum class TrajectoryFormat { kTum, kKitti, kEuroc, kTartanAir };

// "tum" | "kitti" | "euroc" | "tartanair" <-> enum. Parse throws InvalidArgument listing the choices.
TrajectoryFormat ParseTrajectoryFormat(const std::string& name);
std::string ToString(TrajectoryFormat format);

struct Trajectory {
  // timestamps[i]: seconds (TUM/EuRoC) or the frame index (KITTI/TartanAir, see has_timestamps).
  std::vector<double> timestamps;
  // poses[i]: T_wc, camera (or body) -> world, metres.
  std::vector<Eigen::Matrix4d> poses;
  bool has_timestamps = true;

  size_t size() const { return poses.size(); }
  bool empty() const { return poses.empty(); }
  Eigen::Vector3d Position(size_t i) const { return poses[i].block<3, 1>(0, 3); }
  // Positions as 3xN.
  Eigen::Matrix3Xd Positions() const;
  // Keeps only the given indices, in the given order.
  Trajectory Subset(const std::vector<size_t>& ids) const;
};

// Builds a 4x4 pose from a translation and a quaternion (x, y, z, w), normalising the quaternion like
// transformations.quaternion_matrix does. Throws InvalidArgument for a zero quaternion.
Eigen::Matrix4d PoseFromTranslationQuaternion(const Eigen::Vector3d& t, double qx, double qy, double qz,
                                              double qw);
// The unit quaternion (x, y, z, w), w >= 0, of the rotation part of a pose (orthonormalised first).
Eigen::Vector4d QuaternionXyzwFromPose(const Eigen::Matrix4d& pose);

// The format of a trajectory file, told by its content (as evo users expect `--gt groundtruth.csv` to work):
// the first data lines (after '#' comments and blank lines) must agree on one layout:
//   comma-separated, >= 8 numbers, the first an integer of >= 16 digits (nanoseconds)  -> kEuroc
//   whitespace- (or comma-) separated, 8 numbers                                     -> kTum
//   12 numbers                                                                       -> kKitti
//   7 numbers                                                                        -> kTartanAir
// `why` (optional) gets a short reason, e.g. "12 numbers per line". Throws IoError when the file cannot be opened,
// InvalidArgument naming the file when it has no data lines, lines of different layouts, or a layout none of the
// formats has (the message suggests --gt-format / --est-format).
TrajectoryFormat DetectTrajectoryFormat(const std::string& path, std::string* why = nullptr);

// Reads a trajectory file. Throws IoError when the file cannot be opened, InvalidArgument (with file:line)
// on a malformed line, a non-finite value, or an empty file.
Trajectory ReadTrajectory(const std::string& path, TrajectoryFormat format);

// Writes a trajectory (TUM with %.9f-style precision, KITTI 3x4, EuRoC csv, or TartanAir NED). Throws IoError.
void WriteTrajectory(const std::string& path, const Trajectory& trajectory, TrajectoryFormat format);

// The camera -> world trajectory (T_wc = T_cw^-1) of world -> camera poses T_cw (docs/architecture.md §3): the
// one conversion of SLAM and VO results and of a sequence's ground truth. poses_cw[i] at timestamps[i].
Trajectory TrajectoryFromPosesCw(const std::vector<geo::Pose7>& poses_cw, const std::vector<double>& timestamps);

// Conjugation between TartanAir NED axes and OpenCV camera axes (both frames of the pose).
Eigen::Matrix4d NedToOpenCv(const Eigen::Matrix4d& pose_ned);
Eigen::Matrix4d OpenCvToNed(const Eigen::Matrix4d& pose_cv);

}  // namespace eval
}  // namespace d3flow
