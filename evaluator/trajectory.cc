// Trajectory file IO: TUM, KITTI, EuRoC csv and TartanAir readers and writers (see trajectory.h).
#include "evaluator/trajectory.h"

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "common/error.h"

namespace d3flow {
namespace eval {
namespace {

// Splits a line on whitespace (and commas when `commas`), parsing every field as a double.
// Returns false and sets `bad` to the offending field when a field is not a number.
bool ParseNumbers(const std::string& line, bool commas, std::vector<double>* out, std::string* bad) {
  out->clear();
  std::string s = line;
  if (commas) {
    for (char& c : s)
      if (c == ',') c = ' ';
  }
  std::istringstream in(s);
  std::string field;
  while (in >> field) {
    errno = 0;
    char* end = nullptr;
    const double v = std::strtod(field.c_str(), &end);
    if (end == field.c_str() || *end != '\0' || errno == ERANGE) {
      *bad = field;
      return false;
    }
    out->push_back(v);
  }
  return true;
}

bool IsBlankOrComment(const std::string& line) {
  const size_t p = line.find_first_not_of(" \t\r");
  return p == std::string::npos || line[p] == '#';
}

std::string Where(const std::string& path, int line_no) { return path + ":" + std::to_string(line_no); }

}  // namespace

TrajectoryFormat ParseTrajectoryFormat(const std::string& name) {
  if (name == "tum") return TrajectoryFormat::kTum;
  if (name == "kitti") return TrajectoryFormat::kKitti;
  if (name == "euroc") return TrajectoryFormat::kEuroc;
  if (name == "tartanair") return TrajectoryFormat::kTartanAir;
  throw InvalidArgument("unknown trajectory format '" + name + "'; expected one of tum, kitti, euroc, tartanair");
}

std::string ToString(TrajectoryFormat format) {
  switch (format) {
    case TrajectoryFormat::kTum: return "tum";
    case TrajectoryFormat::kKitti: return "kitti";
    case TrajectoryFormat::kEuroc: return "euroc";
    case TrajectoryFormat::kTartanAir: return "tartanair";
  }
  return "?";
}

Eigen::Matrix3Xd Trajectory::Positions() const {
  Eigen::Matrix3Xd p(3, static_cast<Eigen::Index>(poses.size()));
  for (size_t i = 0; i < poses.size(); ++i) p.col(static_cast<Eigen::Index>(i)) = poses[i].block<3, 1>(0, 3);
  return p;
}

Trajectory Trajectory::Subset(const std::vector<size_t>& ids) const {
  Trajectory out;
  out.has_timestamps = has_timestamps;
  out.timestamps.reserve(ids.size());
  out.poses.reserve(ids.size());
  for (size_t i : ids) {
    out.timestamps.push_back(timestamps[i]);
    out.poses.push_back(poses[i]);
  }
  return out;
}

Eigen::Matrix4d PoseFromTranslationQuaternion(const Eigen::Vector3d& t, double qx, double qy, double qz,
                                              double qw) {
  const double n = std::sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
  if (!(n > 0.0) || !std::isfinite(n)) throw InvalidArgument("quaternion has zero or non-finite norm");
  const Eigen::Quaterniond q(qw / n, qx / n, qy / n, qz / n);
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
  pose.block<3, 3>(0, 0) = q.toRotationMatrix();
  pose.block<3, 1>(0, 3) = t;
  return pose;
}

Eigen::Vector4d QuaternionXyzwFromPose(const Eigen::Matrix4d& pose) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(pose.block<3, 3>(0, 0), Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d r = svd.matrixU() * svd.matrixV().transpose();
  Eigen::Quaterniond q(r);
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1.0;
  return Eigen::Vector4d(q.x(), q.y(), q.z(), q.w());
}

Eigen::Matrix4d NedToOpenCv(const Eigen::Matrix4d& pose_ned) {
  Eigen::Matrix4d p = Eigen::Matrix4d::Identity();
  p.block<3, 3>(0, 0) = geo::NedToCv();
  return p * pose_ned * p.transpose();
}

Eigen::Matrix4d OpenCvToNed(const Eigen::Matrix4d& pose_cv) {
  Eigen::Matrix4d p = Eigen::Matrix4d::Identity();
  p.block<3, 3>(0, 0) = geo::NedToCv();
  return p.transpose() * pose_cv * p;
}

TrajectoryFormat DetectTrajectoryFormat(const std::string& path, std::string* why) {
  std::ifstream in(path);
  if (!in) throw IoError(path, "cannot open trajectory file");
  std::string line, bad, layout;
  std::vector<double> v;
  TrajectoryFormat format = TrajectoryFormat::kTum;
  int line_no = 0, seen = 0;
  const std::string hint = " (give the format with --gt-format / --est-format: tum, kitti, euroc, tartanair)";
  while (seen < 20 && std::getline(in, line)) {
    ++line_no;
    if (IsBlankOrComment(line)) continue;
    const bool commas = line.find(',') != std::string::npos;
    if (!ParseNumbers(line, true, &v, &bad)) {
      throw InvalidArgument(Where(path, line_no) + ": cannot tell the trajectory format: '" + bad +
                            "' is not a number" + hint);
    }
    TrajectoryFormat f;
    std::string l;
    // EuRoC csv: the first field is an integer nanosecond timestamp (19 digits for EuRoC's 2014 recordings).
    std::string first = line.substr(line.find_first_not_of(" \t"));
    first = first.substr(0, first.find_first_of(", \t"));
    const bool ns = first.size() >= 16 && first.find_first_not_of("0123456789") == std::string::npos;
    if (commas && v.size() >= 8 && ns) {
      f = TrajectoryFormat::kEuroc;
      l = "comma-separated, nanosecond timestamps";
    } else if (v.size() == 8) {
      f = TrajectoryFormat::kTum;
      l = "8 numbers per line (timestamp tx ty tz qx qy qz qw)";
    } else if (v.size() == 12) {
      f = TrajectoryFormat::kKitti;
      l = "12 numbers per line (3x4 [R|t])";
    } else if (v.size() == 7) {
      f = TrajectoryFormat::kTartanAir;
      l = "7 numbers per line (tx ty tz qx qy qz qw)";
    } else {
      throw InvalidArgument(Where(path, line_no) + ": cannot tell the trajectory format: " + std::to_string(v.size()) +
                            " numbers" + (commas ? " (comma-separated)" : "") +
                            "; TUM has 8, KITTI 12, TartanAir 7, EuRoC csv >= 8 with ns timestamps" + hint);
    }
    if (seen > 0 && f != format) {
      throw InvalidArgument(Where(path, line_no) + ": cannot tell the trajectory format: this line looks like " +
                            ToString(f) + " but the first data line like " + ToString(format) + hint);
    }
    format = f;
    layout = l;
    ++seen;
  }
  if (seen == 0) throw InvalidArgument(path + ": no poses found (cannot tell the trajectory format)");
  if (why) *why = layout;
  return format;
}

Trajectory ReadTrajectory(const std::string& path, TrajectoryFormat format) {
  std::ifstream in(path);
  if (!in) throw IoError(path, "cannot open trajectory file");
  Trajectory traj;
  traj.has_timestamps = format == TrajectoryFormat::kTum || format == TrajectoryFormat::kEuroc;
  std::string line;
  std::vector<double> v;
  std::string bad;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (IsBlankOrComment(line)) continue;
    const bool commas = format == TrajectoryFormat::kEuroc || format == TrajectoryFormat::kTum;
    if (!ParseNumbers(line, commas, &v, &bad)) {
      throw InvalidArgument(Where(path, line_no) + ": '" + bad + "' is not a number (" + ToString(format) +
                            " trajectory)");
    }
    for (double x : v) {
      if (!std::isfinite(x)) throw InvalidArgument(Where(path, line_no) + ": non-finite value");
    }
    const size_t index = traj.poses.size();
    try {
      switch (format) {
        case TrajectoryFormat::kTum: {
          if (v.size() != 8) {
            throw InvalidArgument(std::to_string(v.size()) +
                                  " values, expected 8 (timestamp tx ty tz qx qy qz qw)");
          }
          traj.timestamps.push_back(v[0]);
          traj.poses.push_back(PoseFromTranslationQuaternion({v[1], v[2], v[3]}, v[4], v[5], v[6], v[7]));
          break;
        }
        case TrajectoryFormat::kKitti: {
          if (v.size() != 12) {
            throw InvalidArgument(std::to_string(v.size()) + " values, expected 12 (row-major 3x4 [R|t])");
          }
          Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
          for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 4; ++c) pose(r, c) = v[static_cast<size_t>(4 * r + c)];
          traj.timestamps.push_back(static_cast<double>(index));
          traj.poses.push_back(pose);
          break;
        }
        case TrajectoryFormat::kEuroc: {
          if (v.size() < 8) {
            throw InvalidArgument(std::to_string(v.size()) +
                                  " values, expected at least 8 (timestamp_ns, px, py, pz, qw, qx, qy, qz)");
          }
          traj.timestamps.push_back(v[0] * 1e-9);
          traj.poses.push_back(PoseFromTranslationQuaternion({v[1], v[2], v[3]}, v[5], v[6], v[7], v[4]));
          break;
        }
        case TrajectoryFormat::kTartanAir: {
          if (v.size() != 7) {
            throw InvalidArgument(std::to_string(v.size()) + " values, expected 7 (tx ty tz qx qy qz qw, NED)");
          }
          traj.timestamps.push_back(static_cast<double>(index));
          traj.poses.push_back(
              NedToOpenCv(PoseFromTranslationQuaternion({v[0], v[1], v[2]}, v[3], v[4], v[5], v[6])));
          break;
        }
      }
    } catch (const InvalidArgument& e) {
      throw InvalidArgument(Where(path, line_no) + ": " + e.what() + " (" + ToString(format) + " trajectory)");
    }
  }
  if (traj.empty()) throw InvalidArgument(path + ": no poses found (" + ToString(format) + " trajectory)");
  return traj;
}

void WriteTrajectory(const std::string& path, const Trajectory& trajectory, TrajectoryFormat format) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw IoError(path, "cannot open for writing");
  if (format == TrajectoryFormat::kEuroc) {
    std::fprintf(f, "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],"
                    "q_RS_z []\n");
  }
  for (size_t i = 0; i < trajectory.size(); ++i) {
    const Eigen::Matrix4d& pose =
        format == TrajectoryFormat::kTartanAir ? OpenCvToNed(trajectory.poses[i]) : trajectory.poses[i];
    const Eigen::Vector3d t = pose.block<3, 1>(0, 3);
    if (format == TrajectoryFormat::kKitti) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) std::fprintf(f, r + c == 0 ? "%.9e" : " %.9e", pose(r, c));
      std::fprintf(f, "\n");
      continue;
    }
    const Eigen::Vector4d q = QuaternionXyzwFromPose(pose);
    switch (format) {
      case TrajectoryFormat::kTum:
        std::fprintf(f, "%.9f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", trajectory.timestamps[i], t.x(), t.y(),
                     t.z(), q(0), q(1), q(2), q(3));
        break;
      case TrajectoryFormat::kEuroc:
        std::fprintf(f, "%.0f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f\n", std::round(trajectory.timestamps[i] * 1e9),
                     t.x(), t.y(), t.z(), q(3), q(0), q(1), q(2));
        break;
      case TrajectoryFormat::kTartanAir:
        std::fprintf(f, "%.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", t.x(), t.y(), t.z(), q(0), q(1), q(2), q(3));
        break;
      case TrajectoryFormat::kKitti: break;
    }
  }
  if (std::fclose(f) != 0) throw IoError(path, "write failed");
}

Trajectory TrajectoryFromPosesCw(const std::vector<geo::Pose7>& poses_cw, const std::vector<double>& timestamps) {
  if (poses_cw.size() != timestamps.size())
    throw InvalidArgument("TrajectoryFromPosesCw: " + std::to_string(poses_cw.size()) + " poses but " +
                          std::to_string(timestamps.size()) + " timestamps");
  Trajectory t;
  for (size_t k = 0; k < poses_cw.size(); ++k) {
    t.timestamps.push_back(timestamps[k]);
    t.poses.push_back(geo::PoseFromVec7(poses_cw[k]).inverse().matrix());
  }
  return t;
}

}  // namespace eval
}  // namespace d3flow
