// Outputs of a SLAM run: the report table (markdown / CSV / JSON), the TUM trajectory (camera -> world), the PLY
// point cloud, the plots and keyframe pictures, and the classical ORB VO baseline row.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "common/dir.h"
#include "common/error.h"
#include "core/net/d3flow_net.h"
#include "core/net/weights.h"
#include "evaluator/ply.h"
#include "evaluator/report.h"
#include "tests/evaluator/slam/test_util.h"
#include "tests/shared_data.h"
#ifdef D3FLOW_EVALUATOR_HAS_OPENCV
#include "evaluator/baseline_vo.h"
#include "evaluator/plot.h"
#endif

namespace d3flow {
namespace eval {
namespace {

namespace fs = std::filesystem;

class SlamOutputs : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    seq_ = new data::Sequence(SynthSequence(testing::TinyScene(24, 1, 21), "outputs"));
    run_ = new SequenceRun(RunSequence(*seq_, testing::TinyRun(slam::Mode::kStereo)));
    std::printf("stereo oracle run: ATE %.4g m over %.3f m, %lld keyframes\n", run_->ate_rmse, run_->path_length,
                (long long)run_->result.stats.keyframes);
    if (run_->evaluated) {
      const auto& e = run_->report.Get("ape_trans").errors;
      for (size_t k = 0; k < e.size(); ++k) std::printf("%.3f%s", e[k], k + 1 < e.size() ? " " : "\n");
    }
    dir_ = (fs::temp_directory_path() / ("d3flow_slam_outputs_" + std::to_string(::getpid()))).string();
    fs::create_directories(dir_);
  }
  static void TearDownTestSuite() {
    RemoveAll(dir_);
    delete run_;
    delete seq_;
  }
  static data::Sequence* seq_;
  static SequenceRun* run_;
  static std::string dir_;
};
data::Sequence* SlamOutputs::seq_ = nullptr;
SequenceRun* SlamOutputs::run_ = nullptr;
std::string SlamOutputs::dir_;

TEST_F(SlamOutputs, ReportFormats) {
  ASSERT_TRUE(run_->evaluated) << run_->note;
  EXPECT_LE(run_->ate_rmse, 0.01 * run_->path_length);
  ReportRow r;
  r.sequence = "outputs";
  r.method = run_->method;
  r.mode = "stereo";
  r.alignment = "se3";
  r.frames = int64_t(run_->estimate.size());
  r.keyframes = run_->result.stats.keyframes;
  r.evaluated = true;
  r.ate_rmse = run_->ate_rmse;
  r.rpe_trans = run_->rpe_trans;
  r.rpe_rot_deg = run_->rpe_rot_deg;
  r.path_length = run_->path_length;
  r.fps = run_->fps;
  r.peak_memory_bytes = run_->result.stats.peak_device_bytes;
  ReportRow bad = r;
  bad.sequence = "x,\"y\"";
  bad.evaluated = false;
  bad.note = "no ground truth";
  const std::string md = FormatRows({r, bad}, ReportFormat::kMarkdown);
  EXPECT_NE(md.find("| sequence | method |"), std::string::npos);
  EXPECT_NE(md.find("| - |"), std::string::npos);
  const std::string csv = FormatRows({r, bad}, ReportFormat::kCsv);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 3);
  EXPECT_NE(csv.find("\"x,\"\"y\"\"\""), std::string::npos);
  const std::string js = FormatRows({r, bad}, ReportFormat::kJson);
  EXPECT_NE(js.find("\"ate_rmse\": null"), std::string::npos);
  EXPECT_NE(js.find("\"sequence\": \"outputs\""), std::string::npos);
  std::printf("%s", md.c_str());
}

TEST_F(SlamOutputs, TumTrajectoryRoundTrip) {
  const std::string p = dir_ + "/est.tum";
  WriteTumTrajectory(p, run_->estimate);
  Trajectory t = ReadTrajectory(p, TrajectoryFormat::kTum);
  ASSERT_EQ(t.size(), run_->estimate.size());
  EXPECT_NEAR((t.Position(5) - run_->estimate.Position(5)).norm(), 0.0, 1e-6);
  EXPECT_EQ(run_->estimate.size(), size_t(seq_->num_frames));
}

// The motion filter per frame: the oracle's statistic is the ground-truth mean |flow| against the last keyframe at
// 1/8 resolution, so a frame passed exactly when it exceeds TinyRun's 0.6, the statistic grows between keyframes
// on this steadily moving scene, and every final keyframe passed; the CSV holds the same numbers.
TEST_F(SlamOutputs, MotionFilterLog) {
  const slam::SlamResult& r = run_->result;
  const size_t n = r.frame_index.size();
  ASSERT_EQ(r.motion.size(), n);
  ASSERT_EQ(r.passed_filter.size(), n);
  ASSERT_GT(n, 2u);
  EXPECT_TRUE(std::isnan(r.motion[0]));
  EXPECT_TRUE(r.passed_filter[0]);
  const double thresh = testing::TinyRun(slam::Mode::kStereo).slam.filter_thresh;
  int grew = 0, pairs = 0;
  for (size_t k = 1; k < n; ++k) {
    ASSERT_TRUE(std::isfinite(r.motion[k])) << "frame " << k;
    EXPECT_GE(r.motion[k], 0.0);
    EXPECT_EQ(bool(r.passed_filter[k]), r.motion[k] > thresh) << "frame " << k << ": " << r.motion[k];
    if (r.is_keyframe[k]) {
      EXPECT_TRUE(r.passed_filter[k]) << "frame " << k;
    }
    // Consecutive frames measured against the same keyframe: the motion since it grows.
    if (!r.passed_filter[k - 1] && k >= 2) {
      ++pairs;
      grew += r.motion[k] > r.motion[k - 1];
    }
  }
  std::printf("motion filter: %d of %d same-keyframe steps grew\n", grew, pairs);
  ASSERT_GT(pairs, 0);
  EXPECT_GE(grew, pairs * 3 / 4) << grew << " of " << pairs;
  const std::string path = dir_ + "/motion_filter.csv";
  WriteMotionFilterCsv(path, r);
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "frame_index,timestamp,motion_px,passed_filter,keyframe");
  size_t rows = 0;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string idx, t, m, p, kf;
    std::getline(ss, idx, ','), std::getline(ss, t, ','), std::getline(ss, m, ','), std::getline(ss, p, ',');
    std::getline(ss, kf, ',');
    ASSERT_LT(rows, n);
    EXPECT_EQ(std::stoll(idx), r.frame_index[rows]);
    if (rows == 0) {
      EXPECT_TRUE(m.empty());
    } else {
      EXPECT_NEAR(std::stod(m), r.motion[rows], 1e-5 * (1 + r.motion[rows]));
    }
    EXPECT_EQ(p, r.passed_filter[rows] ? "1" : "0");
    EXPECT_EQ(kf, r.is_keyframe[rows] ? "1" : "0");
    ++rows;
  }
  EXPECT_EQ(rows, n);
  EXPECT_THROW(WriteMotionFilterCsv(dir_ + "/no/such/dir/m.csv", r), IoError);
}

TEST_F(SlamOutputs, PointCloud) {
  const std::string p = dir_ + "/cloud.ply";
  const int64_t n = WritePointCloudPly(p, run_->result);
  EXPECT_GT(n, 100);
  std::ifstream f(p, std::ios::binary);
  std::string magic;
  std::getline(f, magic);
  EXPECT_EQ(magic, "ply");
  EXPECT_GT(fs::file_size(p), size_t(n) * 15);
  // Stereo: metric depths; points lie inside the synthetic room (a few metres).
  EXPECT_LT(n, int64_t(run_->result.keyframes.size()) * run_->result.ht * run_->result.wd + 1);
}

#ifdef D3FLOW_EVALUATOR_HAS_OPENCV
TEST_F(SlamOutputs, PlotsAndPictures) {
  PlotTrajectories(dir_ + "/traj.png", run_->report.gt_associated, run_->report.est_aligned, "outputs");
  EXPECT_GT(fs::file_size(dir_ + "/traj.png"), 1000u);
  EXPECT_GE(WriteKeyframeVisuals(dir_ + "/kf", run_->result, 3), 5);
  EXPECT_THROW(PlotTrajectories("/nonexistent_dir/x.png", {}, run_->estimate, "x"), IoError);
}

TEST_F(SlamOutputs, OrbBaselineRow) {
  for (slam::Mode mode : {slam::Mode::kStereo, slam::Mode::kMono}) {
    BaselineVoOptions o;
    o.mode = mode;
    BaselineVoResult vo = RunBaselineVo(*seq_, o);
    ASSERT_EQ(vo.poses_cw.size(), size_t(seq_->num_frames));
    SequenceRun b;
    b.estimate = eval::TrajectoryFromPosesCw(vo.poses_cw, vo.timestamps);
    b.ground_truth = GroundTruthTrajectory(*seq_, vo.frame_index);
    EvaluateRun(&b, mode, 1.0);
    std::printf("orb-vo %s: ATE %.4f m over a %.3f m path (%.1f%%), %lld keyframes, %lld lost, SLAM oracle ATE %.4f\n",
                slam::ToString(mode).c_str(), b.ate_rmse, b.path_length,
                b.path_length > 0 ? 100 * b.ate_rmse / b.path_length : 0.0, (long long)vo.keyframes,
                (long long)vo.lost_frames, run_->ate_rmse);
    EXPECT_TRUE(b.evaluated || !b.note.empty());
    for (const auto& p : b.estimate.poses) EXPECT_TRUE(p.allFinite());
  }
}
#endif

TEST(SynthSpec, ParsesAndNamesBadKeys) {
  auto o = ParseSynthSpec("synth:frames=12,width=96,height=64,dynamic=2,seed=3");
  EXPECT_EQ(o.num_frames, 12);
  EXPECT_EQ(o.width, 96);
  EXPECT_EQ(o.num_dynamic_objects, 2);
  EXPECT_THROW(ParseSynthSpec("synth:frames=abc"), InvalidArgument);
  try {
    ParseSynthSpec("synth:colour=red");
    ADD_FAILURE();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("colour"), std::string::npos);
  }
  auto seqs = OpenDataset("synth:frames=5,width=64,height=48");
  ASSERT_EQ(seqs.size(), 1u);
  EXPECT_EQ(seqs[0].num_frames, 5);
  EXPECT_THROW(OpenDataset("/nonexistent/path"), IoError);
}

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
// `d3flow eval <folder>` finds the real-dataset layouts by itself: the EuRoC sample of ../shared/data opens as a
// stereo EuRoC sequence with kind auto, and a folder holding nothing names every layout it looked for.
TEST(OpenDatasetKinds, AutoFindsRealLayoutsAndNamesWhatItTried) {
  const std::string euroc = shared_data::Path("euroc_v101_first12");
  const std::string empty = (fs::temp_directory_path() / ("d3flow_kinds_" + std::to_string(::getpid()))).string();
  fs::create_directories(empty);
  std::string detected;
  try {
    OpenDataset(empty, "auto", &detected);
    ADD_FAILURE() << "an empty folder opened as " << detected;
  } catch (const IoError& e) {
    const std::string m = e.what();
    for (const char* k : {"tartanair", "pointodyssey", "tum", "euroc", "kitti", "vkitti2"})
      EXPECT_NE(m.find(std::string("[") + k + ":"), std::string::npos) << k << " missing from: " << m;
  }
  RemoveAll(empty);
  D3FLOW_REQUIRE_SHARED_DATA("euroc_v101_first12");
  const auto seqs = OpenDataset(euroc, "auto", &detected);
  EXPECT_EQ(detected, "euroc");
  ASSERT_EQ(seqs.size(), 1u);
  EXPECT_EQ(seqs[0].num_frames, 12);
  EXPECT_TRUE(bool(seqs[0].load_right));
  EXPECT_GT(seqs[0].baseline, 0.09);  // EuRoC's stereo baseline is about 0.11 m
  EXPECT_LT(seqs[0].baseline, 0.13);
  EXPECT_EQ(seqs[0].load_left(0).height, seqs[0].height);
  // The same folder named with another kind fails with that kind's message.
  EXPECT_THROW(OpenDataset(euroc, "tum"), IoError);
}
#endif

// A motion-filter threshold stored with the weights (d3flow export --filter-thresh) is what the run uses, unless
// the caller set its own: 1e9 lets no frame through the filter (one keyframe), 1e-9 lets every frame through
// (initialised after warm-up).
TEST(SlamWeights, StoredFilterThresholdIsUsedUnlessOverridden) {
  const data::Sequence seq = SynthSequence(testing::TinyScene(8, 0, 5), "filter");
  const std::string path = (fs::temp_directory_path() / ("d3flow_filter_" + std::to_string(::getpid()) + ".pt")).string();
  net::D3FlowNet model;
  SlamRunOptions o = testing::TinyRun(slam::Mode::kMono);
  o.oracle = false;
  o.weights = path;
  o.slam.backend = false;
  net::CheckpointMeta meta;
  meta.filter_thresh = 1e9;
  net::SaveCheckpoint(model, path, meta);
  const SequenceRun high = RunSequence(seq, o);
  EXPECT_EQ(high.filter_thresh, 1e9);
  EXPECT_EQ(high.result.stats.keyframes, 1);
  meta.filter_thresh = 1e-9;
  net::SaveCheckpoint(model, path, meta);
  const SequenceRun low = RunSequence(seq, o);
  EXPECT_EQ(low.filter_thresh, 1e-9);
  EXPECT_GE(low.result.stats.keyframes, o.slam.warmup);  // every frame a candidate (keyframe removal may drop some)
  o.weights_filter_thresh = false;  // `d3flow eval --filter-thresh`
  const SequenceRun own = RunSequence(seq, o);
  EXPECT_EQ(own.filter_thresh, o.slam.filter_thresh);
  // The keyframe-removal threshold and the motion model travel the same way.
  EXPECT_EQ(own.keyframe_thresh, o.slam.keyframe_thresh);
  EXPECT_EQ(own.motion_damping, 0.0);
  meta.keyframe_thresh = 0.25;
  meta.motion_damping = 0.5;
  net::SaveCheckpoint(model, path, meta);
  const SequenceRun kf = RunSequence(seq, o);
  EXPECT_EQ(kf.keyframe_thresh, 0.25);
  EXPECT_EQ(kf.motion_damping, 0.5);
  o.weights_keyframe_thresh = false;  // `d3flow eval --keyframe-thresh / --motion-damping`
  o.weights_motion_damping = false;
  const SequenceRun own2 = RunSequence(seq, o);
  EXPECT_EQ(own2.keyframe_thresh, o.slam.keyframe_thresh);
  EXPECT_EQ(own2.motion_damping, o.slam.motion_damping);
  std::remove(path.c_str());
}

// The one place that applies the recorded settings (RunSequence and `d3flow bench-slam --keyframe-every 0` both call
// it): a recorded value wins only where the caller left the field to the weights, and the description names where
// every value came from.
TEST(SlamWeights, ApplyRecordedSettingsSaysWhereEachValueCameFrom) {
  SlamRunOptions o;
  net::CheckpointMeta none;  // weights that record nothing: SlamOptions' defaults stay
  EXPECT_EQ(ApplyRecordedSettings(none, &o), "filter 2.4 (default), keyframe_thresh 4 (default), motion_damping 0 (default)");
  net::CheckpointMeta meta;
  meta.filter_thresh = 0.3;
  meta.keyframe_thresh = 1.0;
  meta.motion_damping = 0.5;
  EXPECT_EQ(ApplyRecordedSettings(meta, &o),
            "filter 0.3 (weights), keyframe_thresh 1 (weights), motion_damping 0.5 (weights)");
  EXPECT_EQ(o.slam.filter_thresh, 0.3);
  EXPECT_EQ(o.slam.keyframe_thresh, 1.0);
  EXPECT_EQ(o.slam.motion_damping, 0.5);
  SlamRunOptions g;
  g.slam.keyframe_thresh = 2.4;  // e.g. `--keyframe-thresh 2.4`: the caller's value stays
  g.weights_keyframe_thresh = false;
  EXPECT_EQ(ApplyRecordedSettings(meta, &g),
            "filter 0.3 (weights), keyframe_thresh 2.4 (given), motion_damping 0.5 (weights)");
  EXPECT_EQ(g.slam.keyframe_thresh, 2.4);
}

TEST(SlamWeights, RandomWeightsAreSeeded) {
  const data::Sequence seq = SynthSequence(testing::TinyScene(6, 0, 5), "seeded");
  SlamRunOptions o = testing::TinyRun(slam::Mode::kMono);
  o.oracle = false;
  o.slam.backend = false;
  o.slam.warmup = 4;
  o.slam.filter_thresh = 1e-9;  // every frame a candidate: the poses depend on the network's (random) output
  auto positions = [&](uint64_t seed) {
    o.init_seed = seed;
    const SequenceRun r = RunSequence(seq, o);
    std::vector<double> p;
    for (size_t k = 0; k < r.estimate.size(); ++k)
      for (int c = 0; c < 3; ++c) p.push_back(r.estimate.Position(k)(c));
    return p;
  };
  const std::vector<double> a = positions(3), b = positions(3), c = positions(4);
  ASSERT_EQ(a.size(), 6u * 3);
  EXPECT_EQ(a, b);  // same seed: the same run
  EXPECT_NE(a, c);  // another seed: another network, other poses
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
