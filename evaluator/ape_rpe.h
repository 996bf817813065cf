// Trajectory metrics as evo defines them: alignment (none / SE(3) / Sim(3) Umeyama / TartanAir scale), APE
// w.r.t. the translation part, RPE (translation part, rotation angle) and the summary statistics.
//
// Inputs are associated trajectories (pose k of `ref` pairs with pose k of `est`), poses T_wc in metres.
// APE (translation):  e_k = | p_est,k - p_ref,k |                                      (after alignment)
// RPE for a pair (i, j):  E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j),  Q = reference, P = estimate, where the inverse of a
//   pose is [R^T | -R^T t] (evo's se3_inverse); translation error |t(E)| (m), rotation error = the angle of
//   R(E) in degrees, computed like scipy's Rotation.from_matrix(R).magnitude() (Markley's quaternion, then
//   2 atan2(|v|, |w|)) so non-orthonormal inputs give evo's value.
// RPE pairs (evo.core.filters.id_pairs_from_delta, from the ESTIMATE's poses unless pairs_from_reference):
//   frames, consecutive: ids 0, d, 2d, ...; pairs (ids[k], ids[k+1]).
//   frames, all pairs:   (i, i + d) for every i with i + d < N.
//   metres, consecutive: walking the path, an index i is kept when the path length accumulated since the last
//                        kept index reaches d (the accumulator then restarts at 0; index 0 is not kept unless
//                        d <= 0); pairs of consecutive kept indices.
//   metres, all pairs:   for every i < N-1, j > i minimising | L_j - L_i - d | (L = accumulated path length),
//                        kept when that residual is <= rel_delta_tol * d.
// Statistics: rmse = sqrt(mean e^2), mean, median (mean of the two middle values for even counts), std
// (population, ddof = 0), min, max, sse = sum e^2.
#pragma once

#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include "core/geometry/align.h"
#include "evaluator/trajectory.h"

namespace d3flow {
namespace eval {

enum class AlignmentMethod {
  kNone,
  kSE3,       // Umeyama, s = 1 (evo -a)
  kSim3,      // Umeyama with scale (evo -a -s), for monocular estimates
  kTartanAir, // TartanAir tools' evaluate_ate_scale.align: R, t from gt -> est, s = sum|g~|^2 / sum(e~ . R g~)
  kPosYaw     // rpg_trajectory_evaluation's posyaw: yaw about world z + translation, s = 1 (4 DoF; VIO estimates)
};
AlignmentMethod ParseAlignmentMethod(const std::string& name);  // none | se3 | sim3 | tartanair | posyaw
std::string ToString(AlignmentMethod method);
// evo's wording, e.g. "with Sim(3) Umeyama alignment".
std::string AlignmentDescription(AlignmentMethod method);

// The similarity that maps the estimate into the reference frame (identity for kNone). ref and est must be
// associated (same size). Throws InvalidArgument for < 3 pairs (posyaw: < 2) or degenerate positions.
geo::Sim3Alignment ComputeAlignment(const Trajectory& ref, const Trajectory& est, AlignmentMethod method);

// Applies p -> s R p + t to every position and R to every rotation (evo: scale(s), then transform(se3(R, t))).
Trajectory ApplyAlignment(const Trajectory& est, const geo::Sim3Alignment& a);

struct ErrorStatistics {
  size_t count = 0;
  double rmse = 0, mean = 0, median = 0, std = 0, min = 0, max = 0, sse = 0;
};
// Throws InvalidArgument for an empty error list.
ErrorStatistics ComputeStatistics(const std::vector<double>& errors);

// e_k = |p_est,k - p_ref,k| (m). Throws InvalidArgument when the sizes differ.
std::vector<double> ApeTranslationErrors(const Trajectory& ref, const Trajectory& est);

enum class DeltaUnit { kFrames, kMeters };
DeltaUnit ParseDeltaUnit(const std::string& name);  // frames | f | m | meters | metres
std::string ToString(DeltaUnit unit);               // "frames" / "m"

struct RpeOptions {
  double delta = 1.0;                 // frames (integer) or metres, > 0
  DeltaUnit unit = DeltaUnit::kFrames;
  bool all_pairs = false;
  double rel_delta_tol = 0.1;         // metres + all pairs: accepted |path - delta| <= rel_delta_tol * delta
  bool pairs_from_reference = false;  // evo's default: pairs are chosen on the estimate's poses
  // Throws InvalidArgument naming RpeOptions::<field> and the violated constraint.
  void Validate() const;
};

using IdPairs = std::vector<std::pair<size_t, size_t>>;
// Pair selection on one pose list (see the header comment). Throws InvalidArgument when no pair results.
IdPairs RpePairs(const std::vector<Eigen::Matrix4d>& poses, const RpeOptions& options);

enum class RpeRelation { kTranslation, kRotationAngleDeg };
// Errors for the given pairs: |t(E)| (m) or angle(R(E)) (deg).
std::vector<double> RpeErrors(const Trajectory& ref, const Trajectory& est, const IdPairs& pairs,
                              RpeRelation relation);

// Rotation angle (rad, in [0, pi]) of a 3x3 matrix, the way scipy's Rotation.from_matrix(R).magnitude() does it.
double RotationAngle(const Eigen::Matrix3d& r);

// evo's relative_se3(a, b) = se3_inverse(a) * b with se3_inverse(T) = [R^T | -R^T t].
Eigen::Matrix4d RelativePose(const Eigen::Matrix4d& a, const Eigen::Matrix4d& b);

}  // namespace eval
}  // namespace d3flow
