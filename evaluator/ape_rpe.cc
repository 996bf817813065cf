// APE / RPE / alignment / statistics, reproducing evo's definitions (see ape_rpe.h).
#include "evaluator/ape_rpe.h"

#include <Eigen/LU>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>

#include "common/error.h"

namespace d3flow {
namespace eval {
namespace {

std::string Num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

void CheckSameSize(const Trajectory& ref, const Trajectory& est, const char* who) {
  if (ref.size() != est.size()) {
    throw InvalidArgument(std::string(who) + ": reference has " + std::to_string(ref.size()) +
                          " poses, estimate " + std::to_string(est.size()) + "; associate them first");
  }
}

// TartanAir tools (evaluate_ate_scale.align with calc_scale): model = gt, data = est.
// Returns the transform est -> gt frame: p -> R^T (s e - t), i.e. (R^T, -R^T t, s).
geo::Sim3Alignment TartanAirAlignment(const Eigen::Matrix3Xd& gt, const Eigen::Matrix3Xd& est) {
  if (gt.cols() < 3) {
    throw InvalidArgument("TartanAir alignment: " + std::to_string(gt.cols()) + " pairs, at least 3 needed");
  }
  const Eigen::Vector3d mg = gt.rowwise().mean(), me = est.rowwise().mean();
  const Eigen::Matrix3Xd g = gt.colwise() - mg, e = est.colwise() - me;
  const Eigen::Matrix3d w = g * e.transpose();  // sum outer(model_i, data_i)
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(w.transpose(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d d = svd.singularValues();
  if ((d.array() > std::numeric_limits<double>::epsilon()).count() < 2) {
    throw InvalidArgument("TartanAir alignment: degenerate positions (collinear or coincident)");
  }
  Eigen::Vector3d sign = Eigen::Vector3d::Ones();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) sign(2) = -1;
  const Eigen::Matrix3d rot = svd.matrixU() * sign.asDiagonal() * svd.matrixV().transpose();
  const double norms = g.squaredNorm();
  const double dots = (e.array() * (rot * g).array()).sum();
  if (!(std::abs(dots) > 0)) throw InvalidArgument("TartanAir alignment: the estimate has zero spread");
  const double s = norms / dots;
  const Eigen::Vector3d trans = s * me - rot * mg;  // error_i = rot g_i + trans - s e_i
  geo::Sim3Alignment a;
  a.R = rot.transpose();
  a.s = s;
  a.t = -rot.transpose() * trans;
  return a;
}

}  // namespace

AlignmentMethod ParseAlignmentMethod(const std::string& name) {
  if (name == "none") return AlignmentMethod::kNone;
  if (name == "se3") return AlignmentMethod::kSE3;
  if (name == "sim3") return AlignmentMethod::kSim3;
  if (name == "tartanair") return AlignmentMethod::kTartanAir;
  if (name == "posyaw") return AlignmentMethod::kPosYaw;
  throw InvalidArgument("unknown alignment '" + name + "'; expected one of none, se3, sim3, tartanair, posyaw");
}

std::string ToString(AlignmentMethod method) {
  switch (method) {
    case AlignmentMethod::kNone: return "none";
    case AlignmentMethod::kSE3: return "se3";
    case AlignmentMethod::kSim3: return "sim3";
    case AlignmentMethod::kTartanAir: return "tartanair";
    case AlignmentMethod::kPosYaw: return "posyaw";
  }
  return "?";
}

std::string AlignmentDescription(AlignmentMethod method) {
  switch (method) {
    case AlignmentMethod::kNone: return "not aligned";
    case AlignmentMethod::kSE3: return "with SE(3) Umeyama alignment";
    case AlignmentMethod::kSim3: return "with Sim(3) Umeyama alignment";
    case AlignmentMethod::kTartanAir: return "with TartanAir scale alignment";
    case AlignmentMethod::kPosYaw: return "with 4-DoF position + yaw (rpg posyaw) alignment";
  }
  return "?";
}

geo::Sim3Alignment ComputeAlignment(const Trajectory& ref, const Trajectory& est, AlignmentMethod method) {
  CheckSameSize(ref, est, "ComputeAlignment");
  switch (method) {
    case AlignmentMethod::kNone: return geo::Sim3Alignment{};
    case AlignmentMethod::kSE3: return geo::UmeyamaAlignment(est.Positions(), ref.Positions(), false);
    case AlignmentMethod::kSim3: return geo::UmeyamaAlignment(est.Positions(), ref.Positions(), true);
    case AlignmentMethod::kTartanAir: return TartanAirAlignment(ref.Positions(), est.Positions());
    case AlignmentMethod::kPosYaw: return geo::PosYawAlignment(est.Positions(), ref.Positions());
  }
  return geo::Sim3Alignment{};
}

Trajectory ApplyAlignment(const Trajectory& est, const geo::Sim3Alignment& a) {
  Trajectory out = est;
  for (Eigen::Matrix4d& pose : out.poses) {
    pose.block<3, 1>(0, 3) = a.s * (a.R * pose.block<3, 1>(0, 3)) + a.t;
    pose.block<3, 3>(0, 0) = a.R * pose.block<3, 3>(0, 0);
  }
  return out;
}

ErrorStatistics ComputeStatistics(const std::vector<double>& errors) {
  if (errors.empty()) throw InvalidArgument("ComputeStatistics: no errors (no pose pairs)");
  ErrorStatistics st;
  st.count = errors.size();
  const double n = static_cast<double>(errors.size());
  double sum = 0, sse = 0;
  for (double e : errors) {
    sum += e;
    sse += e * e;
  }
  st.sse = sse;
  st.mean = sum / n;
  st.rmse = std::sqrt(sse / n);
  double var = 0;
  for (double e : errors) var += (e - st.mean) * (e - st.mean);
  st.std = std::sqrt(var / n);
  std::vector<double> sorted = errors;
  std::sort(sorted.begin(), sorted.end());
  st.min = sorted.front();
  st.max = sorted.back();
  const size_t m = sorted.size() / 2;
  st.median = sorted.size() % 2 ? sorted[m] : 0.5 * (sorted[m - 1] + sorted[m]);
  return st;
}

std::vector<double> ApeTranslationErrors(const Trajectory& ref, const Trajectory& est) {
  CheckSameSize(ref, est, "ApeTranslationErrors");
  std::vector<double> e(ref.size());
  for (size_t i = 0; i < ref.size(); ++i) e[i] = (est.Position(i) - ref.Position(i)).norm();
  return e;
}

DeltaUnit ParseDeltaUnit(const std::string& name) {
  if (name == "frames" || name == "f") return DeltaUnit::kFrames;
  if (name == "m" || name == "meters" || name == "metres") return DeltaUnit::kMeters;
  throw InvalidArgument("unknown RPE delta unit '" + name + "'; expected frames or m");
}

std::string ToString(DeltaUnit unit) { return unit == DeltaUnit::kFrames ? "frames" : "m"; }

void RpeOptions::Validate() const {
  D3FLOW_CHECK_OPTION(std::isfinite(delta) && delta > 0.0, "RpeOptions", "delta", Num(delta));
  D3FLOW_CHECK_OPTION(unit != DeltaUnit::kFrames || delta == std::floor(delta), "RpeOptions", "delta",
                      Num(delta) + " (frames)");
  D3FLOW_CHECK_OPTION(std::isfinite(rel_delta_tol) && rel_delta_tol >= 0.0, "RpeOptions", "rel_delta_tol",
                      Num(rel_delta_tol));
}

IdPairs RpePairs(const std::vector<Eigen::Matrix4d>& poses, const RpeOptions& options) {
  options.Validate();
  IdPairs pairs;
  const size_t n = poses.size();
  auto pos = [&](size_t i) -> Eigen::Vector3d { return poses[i].block<3, 1>(0, 3); };
  if (options.unit == DeltaUnit::kFrames) {
    const size_t d = static_cast<size_t>(options.delta);
    if (options.all_pairs) {
      for (size_t i = 0; i + d < n; ++i) pairs.emplace_back(i, i + d);
    } else {
      for (size_t i = 0; i + d < n; i += d) pairs.emplace_back(i, i + d);
    }
  } else if (options.all_pairs) {
    std::vector<double> dist(n, 0.0);
    for (size_t i = 1; i < n; ++i) dist[i] = dist[i - 1] + (pos(i) - pos(i - 1)).norm();
    const double tol = options.delta * options.rel_delta_tol;
    for (size_t i = 0; i + 1 < n; ++i) {
      size_t best = i + 1;
      double best_res = std::abs(dist[i + 1] - dist[i] - options.delta);
      for (size_t j = i + 2; j < n; ++j) {
        const double r = std::abs(dist[j] - dist[i] - options.delta);
        if (r < best_res) {
          best_res = r;
          best = j;
        }
      }
      if (best_res <= tol) pairs.emplace_back(i, best);
    }
  } else {
    std::vector<size_t> ids;
    double path = 0.0;
    for (size_t i = 0; i < n; ++i) {
      if (i > 0) path += (pos(i) - pos(i - 1)).norm();
      if (path >= options.delta) {
        ids.push_back(i);
        path = 0.0;
      }
    }
    for (size_t k = 0; k + 1 < ids.size(); ++k) pairs.emplace_back(ids[k], ids[k + 1]);
  }
  if (pairs.empty()) {
    throw InvalidArgument("RPE: delta = " + Num(options.delta) + " (" + ToString(options.unit) +
                          ") produced no pose pairs among " + std::to_string(n) +
                          " poses; use a smaller delta");
  }
  return pairs;
}

Eigen::Matrix4d RelativePose(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b) {
  Eigen::Matrix4d inv = Eigen::Matrix4d::Identity();
  inv.block<3, 3>(0, 0) = a.block<3, 3>(0, 0).transpose();
  inv.block<3, 1>(0, 3) = -a.block<3, 3>(0, 0).transpose() * a.block<3, 1>(0, 3);
  return inv * b;
}

double RotationAngle(const Eigen::Matrix3d& r) {
  // Markley, "Unit quaternion from rotation matrix", JGCD 2008, as scipy implements it: pick the largest of
  // (R00, R11, R22, trace) and build the quaternion (x, y, z, w) from it.
  const double trace = r.trace();
  const double dec[4] = {r(0, 0), r(1, 1), r(2, 2), trace};
  int choice = 0;
  for (int k = 1; k < 4; ++k)
    if (dec[k] > dec[choice]) choice = k;
  double q[4];
  if (choice != 3) {
    const int i = choice, j = (i + 1) % 3, k = (j + 1) % 3;
    q[i] = 1.0 - trace + 2.0 * r(i, i);
    q[j] = r(j, i) + r(i, j);
    q[k] = r(k, i) + r(i, k);
    q[3] = r(k, j) - r(j, k);
  } else {
    q[0] = r(2, 1) - r(1, 2);
    q[1] = r(0, 2) - r(2, 0);
    q[2] = r(1, 0) - r(0, 1);
    q[3] = 1.0 + trace;
  }
  const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  const double v = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) / norm;
  const double w = std::abs(q[3]) / norm;
  return 2.0 * std::atan2(v, w);
}

std::vector<double> RpeErrors(const Trajectory& ref, const Trajectory& est, const IdPairs& pairs,
                              RpeRelation relation) {
  CheckSameSize(ref, est, "RpeErrors");
  std::vector<double> errors;
  errors.reserve(pairs.size());
  for (const auto& p : pairs) {
    if (p.first >= ref.size() || p.second >= ref.size()) throw InvalidArgument("RpeErrors: pair out of range");
    const Eigen::Matrix4d q_rel = RelativePose(ref.poses[p.first], ref.poses[p.second]);
    const Eigen::Matrix4d p_rel = RelativePose(est.poses[p.first], est.poses[p.second]);
    const Eigen::Matrix4d e = RelativePose(q_rel, p_rel);
    if (relation == RpeRelation::kTranslation) {
      errors.push_back(e.block<3, 1>(0, 3).norm());
    } else {
      errors.push_back(RotationAngle(e.block<3, 3>(0, 0)) * 180.0 / M_PI);
    }
  }
  return errors;
}

}  // namespace eval
}  // namespace d3flow
