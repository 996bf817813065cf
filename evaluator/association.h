// Pairing the poses of an estimate with those of a reference trajectory: by timestamp (evo's or the TUM
// benchmark tools' rule) or by index.
//
// kEvo (evo.core.sync.associate_trajectories): let "short" be the trajectory with fewer poses (the reference
//   on a tie). For every short pose i, j = the first index minimising |t_long[j] + o - t_short[i]| over ALL long
//   poses (o = +offset when the long one is the estimate, -offset otherwise); the pair is kept when that
//   difference is <= max_diff. A long pose may be matched more than once. Pairs come out in short-order.
// kTumTools (associate.py of the TUM RGB-D benchmark, used by evaluate_ate.py / evaluate_rpe.py): candidates are
//   all (ref a, est b) with |a - (b + offset)| < max_diff (strict); they are taken greedily in increasing
//   (difference, a, b) order, each timestamp used at most once; the result is sorted by a. Files are read as
//   dictionaries, so a repeated timestamp keeps its last pose.
// kIndex: pose i with pose i (KITTI, TartanAir); both trajectories must have the same length.
// kAuto: kEvo when both trajectories carry timestamps, else kIndex.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "evaluator/trajectory.h"

namespace d3flow {
namespace eval {

enum class AssociationMethod { kAuto, kEvo, kTumTools, kIndex };
AssociationMethod ParseAssociationMethod(const std::string& name);  // auto | evo | tum | index
std::string ToString(AssociationMethod method);

struct AssociationOptions {
  AssociationMethod method = AssociationMethod::kAuto;
  double max_diff = 0.01;  // seconds; evo's default (TUM's tools default to 0.02)
  double offset = 0.0;     // seconds, added to the estimate's timestamps
  // Throws InvalidArgument naming AssociationOptions::<field> and the violated constraint.
  void Validate() const;
};

// Matched indices: ref_ids[k] of the reference pairs with est_ids[k] of the estimate.
struct Association {
  std::vector<size_t> ref_ids;
  std::vector<size_t> est_ids;
  AssociationMethod method = AssociationMethod::kAuto;  // the method actually used (never kAuto)
  size_t size() const { return ref_ids.size(); }
};

// Throws InvalidArgument when no pair is found, when kIndex gets trajectories of different lengths, or when a
// timestamp method is asked for trajectories without timestamps.
Association Associate(const Trajectory& ref, const Trajectory& est, const AssociationOptions& options);

}  // namespace eval
}  // namespace d3flow
