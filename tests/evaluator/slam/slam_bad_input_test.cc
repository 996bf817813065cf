// Bad input to the SLAM runner gives a clear d3flow::InvalidArgument naming the field, or a graceful result --
// never a crash: images of different sizes, an empty sequence, one frame, all-black frames, NaN or zero
// intrinsics, timestamps out of order, a missing right image in stereo mode.
#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "common/error.h"
#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

using testing::TinyRun;
using testing::TinyScene;

data::Sequence Scene(int frames, int dyn = 0) {
  return SynthSequence(TinyScene(frames, dyn, 11), "bad");
}

// Expects InvalidArgument whose message contains every `needle`.
template <typename F>
void ExpectInvalid(F f, std::vector<std::string> needles) {
  try {
    f();
    ADD_FAILURE() << "no exception";
  } catch (const InvalidArgument& e) {
    const std::string m = e.what();
    for (const auto& n : needles) EXPECT_NE(m.find(n), std::string::npos) << "message: " << m << " lacks " << n;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
  }
}

TEST(SlamBadInput, EmptySequence) {
  data::Sequence s = Scene(3);
  s.num_frames = 0;
  s.intrinsics.clear();
  s.timestamps.clear();
  s.gt_poses.clear();
  ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kMono)); }, {"no frames", "num_frames"});
}

// A working size whose correlation volume PyTorch cannot index (int32) is refused before anything is allocated
// (the network is not even loaded), with the limit.
TEST(SlamBadInput, WorkingSizeBeyondTheCorrelationIndexLimit) {
  data::Sequence s = Scene(3);
  SlamRunOptions o = TinyRun(slam::Mode::kMono);
  o.oracle = false;
  o.height = 2400;
  o.width = 3200;
  ExpectInvalid([&] { RunSequence(s, o); }, {"2400x3200", "too large for the network", "46340 cells"});
  o.height = 1488;  // 186 x 248 = 46128 cells: passes this check (then fails on the missing weights, not here)
  o.width = 1984;
  o.weights = "/nonexistent/weights.pt";
  try {
    RunSequence(s, o);
    ADD_FAILURE() << "ran without weights";
  } catch (const std::exception& e) {
    EXPECT_EQ(std::string(e.what()).find("too large for the network"), std::string::npos) << e.what();
  }
}

TEST(SlamBadInput, OneFrameIsGraceful) {
  data::Sequence s = Scene(2);
  s.num_frames = 1;
  s.intrinsics.resize(1);
  s.timestamps.resize(1);
  s.gt_poses.resize(1);
  SequenceRun r = RunSequence(s, TinyRun(slam::Mode::kMono));
  ASSERT_EQ(r.estimate.size(), 1u);
  EXPECT_FALSE(r.result.initialized);
  EXPECT_FALSE(r.evaluated);
  EXPECT_FALSE(r.note.empty());
  EXPECT_NEAR(r.estimate.poses[0](0, 0), 1.0, 1e-9);
}

TEST(SlamBadInput, AllBlackFramesAreGraceful) {
  data::Sequence s = Scene(8);
  s.load_left = [w = s.width, h = s.height](int) { return data::ImageU8(w, h, 3, 0); };
  // The network path (random weights) must not crash on constant images either.
  SlamRunOptions o = TinyRun(slam::Mode::kMono);
  o.oracle = false;
  o.slam.backend_steps1 = 1;
  o.slam.backend_steps2 = 1;
  SequenceRun r = RunSequence(s, o);
  EXPECT_EQ(r.estimate.size(), 8u);
  for (const auto& p : r.estimate.poses) EXPECT_TRUE(p.allFinite());
}

TEST(SlamBadInput, ImagesOfDifferentSizes) {
  data::Sequence s = Scene(6);
  auto orig = s.load_left;
  s.load_left = [orig](int i) { return i == 3 ? data::ImageU8(80, 64, 3, 7) : orig(i); };
  ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kMono)); }, {"frame 3", "different sizes"});
}

TEST(SlamBadInput, NanAndZeroIntrinsics) {
  for (double bad : {std::nan(""), 0.0, -5.0}) {
    data::Sequence s = Scene(5);
    s.intrinsics[2].fx = bad;
    ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kMono)); }, {"intrinsics", "fx"});
  }
  data::Sequence s = Scene(5);
  s.intrinsics[0].cy = std::nan("");
  ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kMono)); }, {"intrinsics"});
  // The SLAM itself names the frame and the FrameInput field (streams that bypass Sequence::Validate).
  s = Scene(5);
  auto f = LoadFrame(s, 0, 120, 160, slam::Mode::kMono);
  f.fx = std::nan("");
  slam::Slam slam(TinyRun(slam::Mode::kMono).slam, MakeOperator(s, TinyRun(slam::Mode::kMono), 120, 160));
  ExpectInvalid([&] { slam.Track(f); }, {"frame 0", "intrinsics", "finite"});
}

TEST(SlamBadInput, TimestampsOutOfOrder) {
  data::Sequence s = Scene(6);
  s.timestamps[4] = s.timestamps[2];
  ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kMono)); }, {"frame 4", "timestamp", "out of order"});
}

TEST(SlamBadInput, StereoWithoutRightImages) {
  data::Sequence s = Scene(4);
  s.load_right = nullptr;
  ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kStereo)); }, {"stereo", "right"});
}

TEST(SlamBadInput, BadOptionsNameTheField) {
  data::Sequence s = Scene(4);
  SlamRunOptions o = TinyRun(slam::Mode::kMono);
  o.slam.filter_thresh = -1;
  ExpectInvalid([&] { RunSequence(s, o); }, {"SlamOptions::filter_thresh"});
  o = TinyRun(slam::Mode::kMono);
  o.slam.max_keyframes = 3;
  ExpectInvalid([&] { RunSequence(s, o); }, {"SlamOptions::max_keyframes"});
  o = TinyRun(slam::Mode::kMono);
  o.width = 100;
  ExpectInvalid([&] { RunSequence(s, o); }, {"SlamRunOptions::width"});
}

TEST(SlamBadInput, OracleWithoutGroundTruth) {
  data::Sequence s = Scene(4);
  s.load_depth = nullptr;
  ExpectInvalid([&] { RunSequence(s, TinyRun(slam::Mode::kMono)); }, {"oracle", "depth"});
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
