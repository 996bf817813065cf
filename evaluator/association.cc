// Timestamp and index association of trajectory pairs, reproducing evo and the TUM benchmark tools.
#include "evaluator/association.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>
#include <tuple>

#include "common/error.h"

namespace d3flow {
namespace eval {
namespace {

std::string Num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// evo.core.sync.matching_time_indices: brute-force nearest neighbour (first minimum, as np.argmin).
void MatchingTimeIndices(const std::vector<double>& stamps_1, const std::vector<double>& stamps_2_raw,
                         double max_diff, double offset_2, std::vector<size_t>* ids_1,
                         std::vector<size_t>* ids_2) {
  std::vector<double> stamps_2 = stamps_2_raw;
  for (double& s : stamps_2) s += offset_2;
  for (size_t i = 0; i < stamps_1.size(); ++i) {
    size_t best = 0;
    double best_diff = std::abs(stamps_2[0] - stamps_1[i]);
    for (size_t j = 1; j < stamps_2.size(); ++j) {
      const double d = std::abs(stamps_2[j] - stamps_1[i]);
      if (d < best_diff) {
        best_diff = d;
        best = j;
      }
    }
    if (best_diff <= max_diff) {
      ids_1->push_back(i);
      ids_2->push_back(best);
    }
  }
}

Association AssociateEvo(const Trajectory& ref, const Trajectory& est, const AssociationOptions& o) {
  Association a;
  a.method = AssociationMethod::kEvo;
  const bool est_longer = est.size() > ref.size();
  if (est_longer) {
    MatchingTimeIndices(ref.timestamps, est.timestamps, o.max_diff, o.offset, &a.ref_ids, &a.est_ids);
  } else {
    MatchingTimeIndices(est.timestamps, ref.timestamps, o.max_diff, -o.offset, &a.est_ids, &a.ref_ids);
  }
  return a;
}

// A TUM-tools file list: timestamp -> index of the last pose with that timestamp.
std::map<double, size_t> TimestampDict(const Trajectory& t) {
  std::map<double, size_t> dict;
  for (size_t i = 0; i < t.size(); ++i) dict[t.timestamps[i]] = i;
  return dict;
}

Association AssociateTumTools(const Trajectory& ref, const Trajectory& est, const AssociationOptions& o) {
  const std::map<double, size_t> first = TimestampDict(ref);
  const std::map<double, size_t> second = TimestampDict(est);
  std::vector<double> second_keys;
  for (const auto& kv : second) second_keys.push_back(kv.first);  // sorted
  // Candidates (diff, a, b) with |a - (b + offset)| < max_diff. A window search over the sorted keys finds
  // exactly the pairs of the all-pairs comparison; the margin only widens the window, the test is exact.
  std::vector<std::tuple<double, double, double>> candidates;
  const double margin = 1e-9 * (1.0 + std::abs(o.max_diff));
  for (const auto& kv : first) {
    const double a = kv.first;
    auto lo = std::lower_bound(second_keys.begin(), second_keys.end(), a - o.offset - o.max_diff - margin);
    for (auto it = lo; it != second_keys.end() && *it <= a - o.offset + o.max_diff + margin; ++it) {
      const double diff = std::abs(a - (*it + o.offset));
      if (diff < o.max_diff) candidates.emplace_back(diff, a, *it);
    }
  }
  std::sort(candidates.begin(), candidates.end());
  std::map<double, bool> used_a, used_b;
  std::vector<std::pair<double, double>> matches;
  for (const auto& c : candidates) {
    const double a = std::get<1>(c), b = std::get<2>(c);
    if (used_a.count(a) || used_b.count(b)) continue;
    used_a[a] = true;
    used_b[b] = true;
    matches.emplace_back(a, b);
  }
  std::sort(matches.begin(), matches.end());
  Association out;
  out.method = AssociationMethod::kTumTools;
  for (const auto& m : matches) {
    out.ref_ids.push_back(first.at(m.first));
    out.est_ids.push_back(second.at(m.second));
  }
  return out;
}

}  // namespace

AssociationMethod ParseAssociationMethod(const std::string& name) {
  if (name == "auto") return AssociationMethod::kAuto;
  if (name == "evo") return AssociationMethod::kEvo;
  if (name == "tum") return AssociationMethod::kTumTools;
  if (name == "index") return AssociationMethod::kIndex;
  throw InvalidArgument("unknown association method '" + name + "'; expected one of auto, evo, tum, index");
}

std::string ToString(AssociationMethod method) {
  switch (method) {
    case AssociationMethod::kAuto: return "auto";
    case AssociationMethod::kEvo: return "evo";
    case AssociationMethod::kTumTools: return "tum";
    case AssociationMethod::kIndex: return "index";
  }
  return "?";
}

void AssociationOptions::Validate() const {
  D3FLOW_CHECK_OPTION(std::isfinite(max_diff) && max_diff >= 0.0, "AssociationOptions", "max_diff",
                      Num(max_diff));
  D3FLOW_CHECK_OPTION(std::isfinite(offset), "AssociationOptions", "offset", Num(offset));
}

Association Associate(const Trajectory& ref, const Trajectory& est, const AssociationOptions& options) {
  options.Validate();
  if (ref.empty() || est.empty()) throw InvalidArgument("Associate: a trajectory is empty");
  AssociationMethod method = options.method;
  if (method == AssociationMethod::kAuto) {
    method = ref.has_timestamps && est.has_timestamps ? AssociationMethod::kEvo : AssociationMethod::kIndex;
  }
  Association a;
  if (method == AssociationMethod::kIndex) {
    if (ref.size() != est.size()) {
      throw InvalidArgument("Associate (by index): the reference has " + std::to_string(ref.size()) +
                            " poses but the estimate " + std::to_string(est.size()) +
                            "; index association needs equal lengths");
    }
    a.method = method;
    for (size_t i = 0; i < ref.size(); ++i) {
      a.ref_ids.push_back(i);
      a.est_ids.push_back(i);
    }
    return a;
  }
  if (!ref.has_timestamps || !est.has_timestamps) {
    throw InvalidArgument("Associate (" + ToString(method) +
                          "): timestamp association needs timestamps in both trajectories (KITTI and "
                          "TartanAir files have none; use index association)");
  }
  a = method == AssociationMethod::kEvo ? AssociateEvo(ref, est, options) : AssociateTumTools(ref, est, options);
  if (a.size() == 0) {
    throw InvalidArgument("Associate (" + ToString(method) + "): found no matching timestamps with max_diff " +
                          Num(options.max_diff) + " s and offset " + Num(options.offset) + " s");
  }
  return a;
}

}  // namespace eval
}  // namespace d3flow
