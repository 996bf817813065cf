// Reproduces every number of ../shared/data/trajectories_evo/REFERENCE_VALUES.txt (evo_ape / evo_rpe and the
// TUM benchmark's evaluate_ate.py on real trajectories) to 1e-5, driven by the file itself.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "common/error.h"
#include "evaluator/evaluate.h"
#include "tests/evaluator/test_data.h"

namespace d3flow {
namespace eval {
namespace {

using testing::FileExists;
using testing::TrajectoriesDir;

// Values are printed with 6 decimals: 1e-5 leaves room for the rounding only.
constexpr double kTol = 1e-5;

// Files that REFERENCE_VALUES.txt mentions but that are not part of the shared data (evo's test data has
// them, the copy here does not). Their lines are skipped explicitly -- and only while the file is absent.
const char* const kAbsentFiles[] = {"freiburg1_xyz-rgbdslam_drift.txt"};

// The result lines at the end of the evo section carry no command. Computing every pair of the files present
// (all orders, max_diff up to 100 s) gives no association with 798 or 2760 pairs nor their unaligned RMSEs
// (2.554174 / 2.702388 m); the counts fit EuRoC sequences of evo's own test data (V102.txt, about 798 poses by its size:
// APE none / SE(3) / Sim(3) with 798 pairs and RPE 1 frame with 797; the 2760-pair APE triple fits
// V101_gt.txt / V101_openvins.txt), which are not in ../shared/data. They are skipped, each listed here by
// its pair count so that any other unlabeled line fails the test.
const std::multiset<int> kUnlabeledPairCounts = {797, 798, 798, 798, 2760, 2760, 2760};

struct Stats {
  int pairs = -1;
  std::map<std::string, double> values;  // rmse, mean, median, std, min, max
  std::string title;
};

// "<title> | pairs=N | rmse=a mean=b median=c std=d min=e max=f"
bool ParseResultLine(const std::string& line, Stats* out) {
  const size_t p1 = line.find(" | pairs=");
  if (p1 == std::string::npos) return false;
  out->title = line.substr(0, p1);
  const size_t p2 = line.find(" | ", p1 + 3);
  out->pairs = std::stoi(line.substr(p1 + 9, p2 - (p1 + 9)));
  std::istringstream rest(line.substr(p2 + 3));
  std::string kv;
  while (rest >> kv) {
    const size_t eq = kv.find('=');
    out->values[kv.substr(0, eq)] = std::stod(kv.substr(eq + 1));
  }
  return out->values.size() == 6;
}

std::vector<std::string> Split(const std::string& s) {
  std::istringstream in(s);
  std::vector<std::string> v;
  std::string w;
  while (in >> w) v.push_back(w);
  return v;
}

void ExpectStats(const MetricResult& m, const Stats& want, const std::string& where) {
  SCOPED_TRACE(where);
  EXPECT_EQ(m.title, want.title);
  EXPECT_EQ(static_cast<int>(m.stats.count), want.pairs);
  EXPECT_NEAR(m.stats.rmse, want.values.at("rmse"), kTol);
  EXPECT_NEAR(m.stats.mean, want.values.at("mean"), kTol);
  EXPECT_NEAR(m.stats.median, want.values.at("median"), kTol);
  EXPECT_NEAR(m.stats.std, want.values.at("std"), kTol);
  EXPECT_NEAR(m.stats.min, want.values.at("min"), kTol);
  EXPECT_NEAR(m.stats.max, want.values.at("max"), kTol);
}

bool MentionsAbsentFile(const std::vector<std::string>& words) {
  for (const auto& w : words)
    for (const char* f : kAbsentFiles)
      if (w == f && !FileExists(TrajectoriesDir() + "/" + f)) return true;
  return false;
}

// `evo_ref FMT REF EST [--align] [--scale] [--rpe DELTA UNIT] [--all_pairs] [--rel angle_deg]`
void RunEvoCase(const std::vector<std::string>& a, const Stats& want, const std::string& where) {
  ASSERT_GE(a.size(), 4u) << where;
  const std::string dir = TrajectoriesDir() + "/";
  TrajectoryEvalOptions o;
  o.gt_path = dir + a[2];
  o.est_path = dir + a[3];
  o.gt_format = ParseTrajectoryFormat(a[1]);
  o.est_format = a[1] == "euroc" ? TrajectoryFormat::kTum : o.gt_format;
  bool align = false, scale = false, rotation = false;
  for (size_t i = 4; i < a.size(); ++i) {
    if (a[i] == "--align") {
      align = true;
    } else if (a[i] == "--scale") {
      scale = true;
    } else if (a[i] == "--all_pairs") {
      o.rpe.all_pairs = true;
    } else if (a[i] == "--rpe") {
      ASSERT_LT(i + 2, a.size()) << where;
      o.compute_rpe = true;
      o.compute_ape = false;
      o.rpe.delta = std::stod(a[i + 1]);
      o.rpe.unit = ParseDeltaUnit(a[i + 2]);
      i += 2;
    } else if (a[i] == "--rel") {
      ASSERT_LT(i + 1, a.size()) << where;
      ASSERT_EQ(a[i + 1], "angle_deg") << where;
      rotation = true;
      ++i;
    } else {
      FAIL() << where << ": unknown flag " << a[i];
    }
  }
  o.alignment = !align ? AlignmentMethod::kNone : scale ? AlignmentMethod::kSim3 : AlignmentMethod::kSE3;
  const EvalReport r = EvaluateTrajectoryFiles(o);
  ExpectStats(r.Get(o.compute_rpe ? (rotation ? "rpe_rot" : "rpe_trans") : "ape_trans"), want, where);
}

// `evaluate_ate.py GT EST --max_difference X`: TUM association (strict <, unique greedy), SE(3) alignment.
void RunTumAteCase(const std::vector<std::string>& a, int want_pairs, double want_rmse, const std::string& where) {
  ASSERT_EQ(a.size(), 5u) << where;
  ASSERT_EQ(a[3], "--max_difference") << where;
  TrajectoryEvalOptions o;
  o.gt_path = TrajectoriesDir() + "/" + a[1];
  o.est_path = TrajectoriesDir() + "/" + a[2];
  o.association.method = AssociationMethod::kTumTools;
  o.association.max_diff = std::stod(a[4]);
  o.alignment = AlignmentMethod::kSE3;
  const EvalReport r = EvaluateTrajectoryFiles(o);
  SCOPED_TRACE(where);
  EXPECT_EQ(static_cast<int>(r.association.size()), want_pairs);
  EXPECT_NEAR(r.Get("ape_trans").stats.rmse, want_rmse, kTol);
}

TEST(ReferenceValues, EveryLineIsReproduced) {
  D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo/REFERENCE_VALUES.txt");
  const std::string path = TrajectoriesDir() + "/REFERENCE_VALUES.txt";
  std::ifstream in(path);
  ASSERT_TRUE(in.good()) << "cannot open " << path;
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);

  int evo_cases = 0, tum_cases = 0, skipped_absent = 0;
  std::multiset<int> unlabeled;
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string& line = lines[i];
    const std::string where = path + ":" + std::to_string(i + 1) + ": " + line;
    if (line.empty() || line[0] == '#') continue;
    if (line.rfind("$ evo_ref ", 0) == 0) {
      ASSERT_LT(i + 1, lines.size()) << where;
      Stats want;
      ASSERT_TRUE(ParseResultLine(lines[i + 1], &want)) << where;
      const std::vector<std::string> args = Split(line.substr(2));
      ++i;
      if (MentionsAbsentFile(args)) {
        ++skipped_absent;  // see kAbsentFiles
        continue;
      }
      RunEvoCase(args, want, where);
      ++evo_cases;
    } else if (line.rfind("$ evaluate_ate.py ", 0) == 0) {
      ASSERT_LT(i + 2, lines.size()) << where;
      int pairs = -1;
      double rmse = -1;
      ASSERT_EQ(std::sscanf(lines[i + 1].c_str(), "compared_pose_pairs %d pairs", &pairs), 1) << where;
      ASSERT_EQ(std::sscanf(lines[i + 2].c_str(), "absolute_translational_error.rmse %lf m", &rmse), 1) << where;
      const std::vector<std::string> args = Split(line.substr(2));
      i += 2;
      if (MentionsAbsentFile(args)) {
        ++skipped_absent;
        continue;
      }
      RunTumAteCase(args, pairs, rmse, where);
      ++tum_cases;
    } else {
      Stats s;
      ASSERT_TRUE(ParseResultLine(line, &s)) << "unexpected line " << where;
      unlabeled.insert(s.pairs);  // a result line without its command: see kUnlabeledPairCounts
    }
  }
  EXPECT_EQ(unlabeled, kUnlabeledPairCounts);
  // 25 evo commands minus 1 with the absent drift file; 10 evaluate_ate.py runs minus 2 with it.
  EXPECT_EQ(evo_cases, 24);
  EXPECT_EQ(tum_cases, 8);
  EXPECT_EQ(skipped_absent, 3);
}

// The unlabeled lines do not come from any pair of the files present: no association of two TUM files here
// gives 798 or 2760 pairs (evo rule, max_diff 0.01 s as in the header of REFERENCE_VALUES.txt).
TEST(ReferenceValues, UnlabeledLinesAreNotFromTheFilesPresent) {
  D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo");
  const std::vector<std::string> tum = {"fr2_desk_ORB.txt", "fr2_desk_ORB_kf_mono.txt", "fr2_desk_groundtruth.txt",
                                        "freiburg1_xyz-ORB_kf_mono.txt", "freiburg1_xyz-groundtruth.txt",
                                        "freiburg1_xyz-rgbdslam.txt", "freiburg1_xyz-rgbdslam_drift_short.txt"};
  std::vector<Trajectory> t;
  for (const auto& f : tum) t.push_back(ReadTrajectory(TrajectoriesDir() + "/" + f, TrajectoryFormat::kTum));
  for (size_t i = 0; i < t.size(); ++i) {
    for (size_t j = 0; j < t.size(); ++j) {
      if (i == j) continue;
      size_t n = 0;
      try {
        n = Associate(t[i], t[j], AssociationOptions{}).size();
      } catch (const InvalidArgument&) {
        continue;  // different sequences: no common timestamps
      }
      EXPECT_NE(n, 798u) << tum[i] << " vs " << tum[j];
      EXPECT_NE(n, 2760u) << tum[i] << " vs " << tum[j];
    }
  }
  // KITTI files pair by index: 4541 poses each.
  EXPECT_EQ(ReadTrajectory(TrajectoriesDir() + "/KITTI_00_SPTAM.txt", TrajectoryFormat::kKitti).size(), 4541u);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
