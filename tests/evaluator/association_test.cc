// Tests of trajectory association: evo's nearest-timestamp rule, the TUM tools' greedy rule, index pairing.
#include "evaluator/association.h"

#include <gtest/gtest.h>

#include <vector>

#include "common/error.h"

namespace d3flow {
namespace eval {
namespace {

Trajectory WithStamps(const std::vector<double>& stamps) {
  Trajectory t;
  for (double s : stamps) {
    t.timestamps.push_back(s);
    t.poses.push_back(Eigen::Matrix4d::Identity());
  }
  return t;
}

AssociationOptions Opts(AssociationMethod m, double max_diff, double offset = 0.0) {
  AssociationOptions o;
  o.method = m;
  o.max_diff = max_diff;
  o.offset = offset;
  return o;
}

TEST(Association, EvoNearestIsInclusiveAndMayReuseAPose) {
  // Dyadic stamps so the differences are exact: 0.25 <= max_diff 0.25 is kept (evo uses <=).
  const Trajectory ref = WithStamps({0.0, 1.0, 2.0, 3.0, 4.0});
  const Trajectory est = WithStamps({0.75, 1.25, 3.5});
  const Association a = Associate(ref, est, Opts(AssociationMethod::kEvo, 0.25));
  EXPECT_EQ(a.method, AssociationMethod::kEvo);
  EXPECT_EQ(a.est_ids, (std::vector<size_t>{0, 1}));
  EXPECT_EQ(a.ref_ids, (std::vector<size_t>{1, 1}));  // both match ref 1.0; 3.5 is 0.5 away from 3 and 4
}

TEST(Association, EvoOffsetAppliesToTheEstimateWhicheverIsLonger) {
  const Trajectory ref = WithStamps({10.0, 11.0, 12.0});
  const Trajectory est_short = WithStamps({9.5, 10.5});
  const Trajectory est_long = WithStamps({9.5, 10.5, 11.5, 12.5});
  // est + 0.5 == ref stamps
  Association a = Associate(ref, est_short, Opts(AssociationMethod::kEvo, 0.01, 0.5));
  EXPECT_EQ(a.ref_ids, (std::vector<size_t>{0, 1}));
  EXPECT_EQ(a.est_ids, (std::vector<size_t>{0, 1}));
  a = Associate(ref, est_long, Opts(AssociationMethod::kEvo, 0.01, 0.5));
  EXPECT_EQ(a.ref_ids, (std::vector<size_t>{0, 1, 2}));
  EXPECT_EQ(a.est_ids, (std::vector<size_t>{0, 1, 2}));
}

TEST(Association, TumToolsIsStrictAndUnique) {
  const Trajectory ref = WithStamps({0.0, 1.0, 2.0});
  const Trajectory est = WithStamps({0.875, 1.0625, 2.25});
  // |2.0 - 2.25| = 0.25 is not < 0.25; 1.0 goes to the closer 1.0625 and 0.875 is left without a partner.
  const Association a = Associate(ref, est, Opts(AssociationMethod::kTumTools, 0.25));
  EXPECT_EQ(a.ref_ids, (std::vector<size_t>{1}));
  EXPECT_EQ(a.est_ids, (std::vector<size_t>{1}));
  // evo's rule on the same input keeps 3 pairs (reuse allowed, <=).
  EXPECT_EQ(Associate(ref, est, Opts(AssociationMethod::kEvo, 0.25)).size(), 3u);
}

TEST(Association, IndexNeedsEqualLengthsAndAutoPicksIt) {
  Trajectory a = WithStamps({0, 1, 2});
  Trajectory b = WithStamps({0, 1, 2});
  a.has_timestamps = b.has_timestamps = false;
  const Association r = Associate(a, b, AssociationOptions{});
  EXPECT_EQ(r.method, AssociationMethod::kIndex);
  EXPECT_EQ(r.size(), 3u);
  b.timestamps.push_back(3);
  b.poses.push_back(Eigen::Matrix4d::Identity());
  EXPECT_THROW(Associate(a, b, AssociationOptions{}), InvalidArgument);
  EXPECT_THROW(Associate(a, a, Opts(AssociationMethod::kEvo, 0.01)), InvalidArgument);  // no timestamps
}

TEST(Association, NoMatchAndBadOptionsThrow) {
  const Trajectory ref = WithStamps({0.0, 1.0});
  const Trajectory est = WithStamps({5.0});
  EXPECT_THROW(Associate(ref, est, AssociationOptions{}), InvalidArgument);
  try {
    Associate(ref, ref, Opts(AssociationMethod::kEvo, -1.0));
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("AssociationOptions::max_diff"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
