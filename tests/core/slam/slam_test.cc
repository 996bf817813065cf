// Unit tests of core/slam: SlamOptions::Validate names the field, presets, FrameBuffer slot shifting, factor-graph
// edges, Slam::Track rejecting bad frames, the stop flag, and the D3FlowNet update operator end to end.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <map>
#include <string>
#include <utility>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "core/net/d3flow_net.h"
#include "core/ops/corr_pyramid.h"
#include "core/slam/factor_graph.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/net_operator.h"
#include "core/slam/options.h"
#include "core/slam/profile.h"
#include "core/slam/slam.h"

namespace d3flow {
namespace slam {
namespace {

template <typename F>
std::string InvalidMessage(F f) {
  try {
    f();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

// got against ref (an update's result and the edge state it left), each tensor within tol of max(1, max |ref|):
// target, weight, eta, mask and ref's state tensors (got's state may carry more after them: a volume or hybrid
// state's stored levels); `what` names the run in the failure messages.
void ExpectSameUpdate(const std::pair<UpdateResult, EdgeState>& got, const std::pair<UpdateResult, EdgeState>& ref,
                      double tol, const std::string& what) {
  auto same = [&](const at::Tensor& a, const at::Tensor& b, const std::string& field) {
    ASSERT_EQ(a.sizes(), b.sizes()) << field << ", " << what;
    const double scale = std::max(1.0, b.abs().max().item<double>());
    EXPECT_LT((a - b).abs().max().item<double>(), tol * scale) << field << ", " << what;
  };
  same(got.first.target, ref.first.target, "target");
  same(got.first.weight, ref.first.weight, "weight");
  same(got.first.eta, ref.first.eta, "eta");
  same(got.first.mask, ref.first.mask, "mask");
  ASSERT_GE(got.second.size(), ref.second.size()) << what;
  for (size_t k = 0; k < ref.second.size(); ++k) same(got.second[k], ref.second[k], "state " + std::to_string(k));
}

TEST(SlamOptions, ValidateNamesTheField) {
  SlamOptions o;
  EXPECT_NO_THROW(o.Validate());
  o.warmup = 1;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::warmup"), std::string::npos);
  o = SlamOptions();
  o.mode = Mode::kStereo;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("baseline"), std::string::npos);
  o.baseline = 0.1;
  EXPECT_NO_THROW(o.Validate());
  o.beta = 2;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::beta"), std::string::npos);
  o = SlamOptions();
  o.filler_info_thresh = -1;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::filler_info_thresh"), std::string::npos);
  o = SlamOptions();
  o.operator_edge_chunk = -1;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::operator_edge_chunk"), std::string::npos);
  o = SlamOptions();
  o.operator_edge_pixels = -1;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::operator_edge_pixels"), std::string::npos);
  o = SlamOptions();
  o.filter_iters = 0;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::filter_iters"), std::string::npos);
  o = SlamOptions();
  o.motion_damping = 1.5;
  EXPECT_NE(InvalidMessage([&] { o.Validate(); }).find("SlamOptions::motion_damping"), std::string::npos);
  EXPECT_NE(InvalidMessage([] { ParseMode("quad"); }).find("mono | stereo | rgbd"), std::string::npos);
}

TEST(SlamOptions, PresetsAreDroidDefaults) {
  SlamOptions o;
  ApplyPreset(Preset::kTum, &o);
  EXPECT_DOUBLE_EQ(o.beta, 0.6);
  EXPECT_DOUBLE_EQ(o.filter_thresh, 1.75);
  EXPECT_EQ(o.warmup, 12);
  EXPECT_DOUBLE_EQ(o.keyframe_thresh, 2.25);
  EXPECT_DOUBLE_EQ(o.frontend_thresh, 12);
  EXPECT_DOUBLE_EQ(o.backend_thresh, 15);
  ApplyPreset(Preset::kEuroc, &o);
  EXPECT_EQ(o.warmup, 15);
  EXPECT_EQ(o.frontend_window, 20);
  EXPECT_EQ(o.backend_nms, 2);
  ApplyPreset(Preset::kTartanAir, &o);
  EXPECT_EQ(o.frontend_radius, 1);
  EXPECT_NO_THROW(o.Validate());
  int64_t h, w;
  PresetResolution(Preset::kTartanAir, 480, 640, &h, &w);
  EXPECT_EQ(h, 384);
  EXPECT_EQ(w, 512);
  PresetResolution(Preset::kEth3d, 480, 752, &h, &w);
  EXPECT_EQ(h % 8, 0);
  EXPECT_EQ(w % 8, 0);
  EXPECT_EQ(ParsePreset("eth3d"), Preset::kEth3d);
}

// 4x4 matrix of a (tx ty tz qx qy qz qw) pose and back, written out here (independent of core/geometry).
torch::Tensor PoseMatrix(const torch::Tensor& p7) {
  auto p = p7.to(torch::kDouble);
  const double x = p[3].item<double>(), y = p[4].item<double>(), z = p[5].item<double>(), w = p[6].item<double>();
  auto m = torch::eye(4, torch::kDouble);
  const double r[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                       2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                       2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m[i][j] = r[i * 3 + j];
    m[i][3] = p[i].item<double>();
  }
  return m;
}
torch::Tensor Pose7(double tx, double ty, double tz, double ax, double ay, double az, double angle) {
  const double n = std::sqrt(ax * ax + ay * ay + az * az), s = std::sin(angle / 2) / n;
  return torch::tensor({tx, ty, tz, ax * s, ay * s, az * s, std::cos(angle / 2)}, torch::kDouble);
}

// The damped constant-velocity prediction against matrix products: on a screw motion T_k = D^k T_0 the prediction
// with damping 1 is T_2 exactly, with a doubled gap T_3 (and the gap ratio is capped at 2), with damping 0.5 a
// motion M with M M = D; damping 0 keeps T_1; float32 poses stay float32.
TEST(Slam, PredictKeyframePoseIsConstantVelocity) {
  auto T0 = PoseMatrix(Pose7(0.3, -0.2, 1.0, 0.2, 1.0, -0.4, 0.7));
  auto D = PoseMatrix(Pose7(0.05, 0.01, -0.4, 0.1, 0.9, 0.3, 0.08));
  auto T1 = torch::matmul(D, T0), T2 = torch::matmul(D, T1), T3 = torch::matmul(D, T2);
  auto to7 = [](const torch::Tensor& m) {  // rotation matrix -> quaternion (w > 0 branch: small test rotations)
    auto a = m.accessor<double, 2>();
    const double w = 0.5 * std::sqrt(1 + a[0][0] + a[1][1] + a[2][2]);
    return torch::tensor({a[0][3], a[1][3], a[2][3], (a[2][1] - a[1][2]) / (4 * w), (a[0][2] - a[2][0]) / (4 * w),
                          (a[1][0] - a[0][1]) / (4 * w), w}, torch::kDouble);
  };
  auto p0 = to7(T0), p1 = to7(T1);
  auto near = [](const torch::Tensor& a, const torch::Tensor& b, double tol) {
    return (a - b).abs().max().item<double>() <= tol;
  };
  EXPECT_TRUE(near(PoseMatrix(PredictKeyframePose(p0, p1, 1, 1, 1.0)), T2, 1e-9));
  EXPECT_TRUE(near(PoseMatrix(PredictKeyframePose(p0, p1, 3, 6, 1.0)), T3, 1e-9));
  EXPECT_TRUE(near(PoseMatrix(PredictKeyframePose(p0, p1, 1, 5, 1.0)), T3, 1e-9));   // ratio capped at 2
  EXPECT_TRUE(near(PoseMatrix(PredictKeyframePose(p0, p1, 2, 4, 0.5)), T2, 1e-9));   // 0.5 x ratio 2 = 1
  auto half = torch::matmul(PoseMatrix(PredictKeyframePose(p0, p1, 1, 1, 0.5)), torch::inverse(T1));
  EXPECT_TRUE(near(torch::matmul(half, half), D, 1e-9));
  EXPECT_TRUE(near(PredictKeyframePose(p0, p1, 1, 1, 0.0), p1, 0));
  EXPECT_TRUE(near(PredictKeyframePose(p0, p1, 0, 1, 1.0), p1, 0));  // no gap: no velocity
  auto f = PredictKeyframePose(p0.to(torch::kFloat), p1.to(torch::kFloat), 1, 1, 1.0);
  EXPECT_EQ(f.scalar_type(), torch::kFloat);
  EXPECT_TRUE(near(PoseMatrix(f), T2, 1e-5));
}

// The host prediction (what Slam::PredictPose runs) against the tensor one on random poses: unit quaternions of
// either sign (So3Log's w < 0 branch), rotations from tiny (the Taylor branches) to large, gap ratios below and
// above the cap, and the no-velocity cases, to 1e-9 in float64 component by component (no quaternion sign flip).
TEST(Slam, PredictKeyframePoseHostMatchesTensor) {
  torch::manual_seed(7);
  auto to_pose7 = [](const torch::Tensor& t) {
    geo::Pose7 p;
    for (int j = 0; j < 7; ++j) p[size_t(j)] = t[j].item<double>();
    return p;
  };
  double worst = 0;
  int checked = 0;
  for (int n = 0; n < 200; ++n) {
    auto q0 = torch::randn({4}, torch::kDouble);
    q0 = q0 / q0.norm();
    // The second pose: the first times a relative motion of a random size (1e-6 .. 3 rad, random translation).
    const double angle = std::pow(10.0, -6.0 + 6.5 * torch::rand({1}, torch::kDouble).item<double>());
    auto ax = torch::randn({3}, torch::kDouble);
    auto d = Pose7(0.3 * torch::randn({1}).item<double>(), 0.3 * torch::randn({1}).item<double>(),
                   0.3 * torch::randn({1}).item<double>(), ax[0].item<double>(), ax[1].item<double>(),
                   ax[2].item<double>(), std::min(angle, 3.0));
    if (n % 2) d.slice(0, 3, 7).neg_();  // the same motion, the other quaternion sign
    auto p0 = torch::cat({torch::randn({3}, torch::kDouble), q0});
    auto p1 = geo::Mul(geo::Group::kSE3, d, p0);
    if (n % 3 == 0) p1.slice(0, 3, 7).neg_();
    const double gap_prev = 1 + n % 4, gap_new = 1 + (n / 4) % 9, damping = (n % 5) / 4.0;
    auto want = PredictKeyframePose(p0, p1, gap_prev, gap_new, damping);
    const auto got = PredictKeyframePose(to_pose7(p0), to_pose7(p1), gap_prev, gap_new, damping);
    for (int j = 0; j < 7; ++j) worst = std::max(worst, std::abs(got[size_t(j)] - want[j].item<double>()));
    ++checked;
  }
  EXPECT_EQ(checked, 200);
  EXPECT_LE(worst, 1e-9);
  // No velocity: the previous pose exactly.
  const geo::Pose7 a{0.1, 0.2, 0.3, 0.0, 0.6, 0.0, 0.8}, b{1.0, -2.0, 0.5, 0.6, 0.0, 0.0, -0.8};
  EXPECT_EQ(PredictKeyframePose(a, b, 1, 1, 0.0), b);
  EXPECT_EQ(PredictKeyframePose(a, b, 0, 1, 1.0), b);
  EXPECT_EQ(PredictKeyframePose(a, b, 1, 0, 1.0), b);
  EXPECT_NE(PredictKeyframePose(a, b, 1, 1, 1.0), b);
}

TEST(FrameBuffer, RemoveShiftsSlotsAndFeatures) {
  FrameBuffer b(6, 2, 3, torch::TensorOptions(), at::kFloat);
  auto& f = b.Feature("fmap", {4, 2, 3});
  for (int k = 0; k < 4; ++k) {
    const int64_t s = b.Append(10 + k, 0.1 * k);
    b.disps[s].fill_(k + 1.0);
    f[s].fill_(100.0 + k);
  }
  b.Remove(1);
  ASSERT_EQ(b.size(), 3);
  EXPECT_EQ(b.frame_index[1], 12);
  EXPECT_FLOAT_EQ(b.disps[1][0][0].item<float>(), 3.0f);
  EXPECT_FLOAT_EQ(b.Feature("fmap")[2][0][0][0].item<float>(), 103.0f);
  EXPECT_GT(b.MemoryBytes(), 0);
  b.Truncate(1);
  EXPECT_EQ(b.size(), 1);
}

// An operator that returns the current induced coordinates (no motion information at all).
class NullOperator : public UpdateOperator {
 public:
  std::string name() const override { return "null"; }
  EncodedFrame Encode(const FrameInput& f) override { return {f.index, {}}; }
  void Store(const EncodedFrame&, FrameBuffer&, int64_t) override {}
  double MotionMagnitude(const FrameBuffer&, int64_t, const EncodedFrame&) override { return 100.0; }
  EdgeState InitEdges(const FrameBuffer&, const at::Tensor&, const at::Tensor&, EdgeCorr) override { return {}; }
  UpdateResult Update(const FrameBuffer& b, const at::Tensor&, const at::Tensor&, const at::Tensor& coords1,
                      const at::Tensor&, EdgeState&) override {
    return {coords1.clone(), at::ones_like(coords1), at::full({b.capacity(), b.ht(), b.wd()}, 1e-3), {}};
  }
};

FrameInput Frame(int64_t i, int64_t h = 32, int64_t w = 48) {
  FrameInput f;
  f.index = i;
  f.timestamp = 0.1 * i;
  f.image = at::full({3, h, w}, 100, at::kByte);
  f.fx = f.fy = 40;
  f.cx = w / 2.0;
  f.cy = h / 2.0;
  return f;
}

// Frames of uniform random pixels, seeded by their index (the same sequence on every call).
FrameProvider RandomFrames(int64_t h, int64_t w) {
  return [h, w](int64_t i) {
    auto f = Frame(i, h, w);
    torch::manual_seed(300 + uint64_t(i));
    f.image = (torch::rand({3, h, w}) * 255).to(at::kByte);
    return f;
  };
}

TEST(FactorGraph, NeighborhoodProximityAndRemoval) {
  FrameBuffer b(12, 4, 6, torch::TensorOptions(), at::kFloat);
  NullOperator op;
  for (int k = 0; k < 8; ++k) {
    const int64_t s = b.Append(k, k);
    b.intrinsics[s].copy_(torch::tensor({5.0, 5.0, 3.0, 2.0}));
    b.poses[s][0] = 0.05 * k;  // a translating camera
  }
  GraphConfig c;
  FactorGraph g(&b, &op, c);
  g.AddNeighborhood(0, 8, 2);
  EXPECT_EQ(g.num_edges(), 2 * (7 + 6));
  g.AddNeighborhood(0, 8, 2);  // duplicates are ignored
  EXPECT_EQ(g.num_edges(), 26);
  auto d = g.Distance({0, 0}, {1, 5}, 0.5, true);
  EXPECT_GT(d[1], d[0]);
  {  // the bidirectional distance (one batch of both directions) is the mean of the two one-way distances
    b.disps.slice(0, 0, 8).uniform_(0.2, 1.0);
    const std::vector<int64_t> ii{0, 2, 7, 3}, jj{1, 5, 4, 3 + 1};
    const auto both = g.Distance(ii, jj, 0.3, true), fwd = g.Distance(ii, jj, 0.3, false), back = g.Distance(jj, ii, 0.3, false);
    for (size_t k = 0; k < ii.size(); ++k) {
      EXPECT_NEAR(both[k], 0.5 * (fwd[k] + back[k]), 1e-9 * std::max(1.0, both[k])) << k;
      EXPECT_GT(std::abs(fwd[k] - back[k]), 0.0) << k;  // asymmetric depths: the two directions differ
    }
    b.disps.fill_(1.0);
  }
  g.Update(1, -1, false, false, 1e-4, 0.1, 1);
  g.RemoveKeyframe(3);
  EXPECT_EQ(b.size(), 7);
  for (int64_t v : g.ii()) EXPECT_LT(v, 7);
  for (size_t k = 0; k < g.ii().size(); ++k) EXPECT_NE(g.ii()[k], g.jj()[k]);
  g.RemoveOlderThan(0);
  EXPECT_EQ(g.num_edges(), 0);
  EXPECT_GT(g.num_inactive(), 0);
  g.AddProximity(0, 0, 1, 1, 1e9, 0.3, false);
  EXPECT_GT(g.num_edges(), 0);
}

// An operator that returns the induced coordinates, shifted by `shift` (1/8 px, x) on column 0, with weight
// `w0` on column 0 and 1 elsewhere.
class ColumnOperator : public NullOperator {
 public:
  ColumnOperator(double shift, double w0) : shift_(shift), w0_(w0) {}
  UpdateResult Update(const FrameBuffer& b, const at::Tensor&, const at::Tensor&, const at::Tensor& coords1,
                      const at::Tensor&, EdgeState&) override {
    auto t = coords1.clone(), w = at::ones_like(coords1);
    t.select(2, 0).select(-1, 0).add_(shift_);
    w.select(2, 0).fill_(w0_);
    return {t, w, at::full({b.capacity(), b.ht(), b.wd()}, 1e-3), {}};
  }

 private:
  double shift_, w0_;
};

// FrameBuffer::depth_info: a DBA sets, per source slot and pixel, the summed mean weight of its edges; the
// filler's motion-only BA (GraphConfig::depth_info_thresh) then ignores pixels that no edge constrained.
TEST(FactorGraph, DepthInfoKeepsUnconstrainedPixelsOutOfTheFiller) {
  const float inf = std::numeric_limits<float>::infinity();
  FrameBuffer b(8, 4, 6, torch::TensorOptions(), at::kFloat);
  for (int k = 0; k < 4; ++k) {
    const int64_t s = b.Append(k, k);
    b.intrinsics[s].copy_(torch::tensor({5.0, 5.0, 3.0, 2.0}));
    b.poses[s][0] = 0.05 * k;
    EXPECT_EQ(b.depth_info[s][1][1].item<float>(), inf);  // no DBA yet: unknown = trusted
  }
  ColumnOperator kf_op(0.0, 0.0);  // column 0 carries no weight in any keyframe edge
  FactorGraph g(&b, &kf_op, GraphConfig());
  g.AddNeighborhood(0, 4, 1);  // 0<->1, 1<->2, 2<->3
  g.Update(1, -1, false, false, 1e-4, 0.1, 1);
  for (int s = 0; s < 4; ++s) {
    const float edges = (s == 0 || s == 3) ? 1.f : 2.f;
    EXPECT_FLOAT_EQ(b.depth_info[s][2][0].item<float>(), 0.f) << s;
    EXPECT_FLOAT_EQ(b.depth_info[s][2][3].item<float>(), edges) << s;
  }
  // The filler: frame 4 posed exactly (between keyframes 0 and 1); the edge 0 -> 4 pulls only on column 0.
  auto filled_pose_moves = [&](double thresh) {
    const int64_t s = b.Append(4, 0.5);
    b.intrinsics[s].copy_(b.intrinsics[0]);
    b.poses[s].copy_(b.poses[0]);
    b.poses[s][0] = 0.025;
    auto before = b.poses[s].clone();
    ColumnOperator fill_op(0.5, 1.0);
    GraphConfig c;
    c.depth_info_thresh = thresh;
    FactorGraph f(&b, &fill_op, c);
    f.AddFactors({0}, {s}, false);
    f.Update(s, s + 1, false, true, 1e-4, 0.1, 1);
    const double moved = (b.poses[s] - before).abs().max().item<double>();
    b.Truncate(4);
    return moved;
  };
  EXPECT_GT(filled_pose_moves(0.0), 1e-4);       // off (DROID): the unconstrained pixels move the pose
  EXPECT_LT(filled_pose_moves(0.1), 1e-7);       // on: they have no weight
  b.Remove(0);  // the information shifts with its slot
  EXPECT_FLOAT_EQ(b.depth_info[0][2][3].item<float>(), 2.f);
  EXPECT_FLOAT_EQ(b.depth_info[2][2][3].item<float>(), 1.f);
  const int64_t s = b.Append(9, 9.0);
  EXPECT_EQ(b.depth_info[s][2][0].item<float>(), inf);
}

TEST(Slam, TrackRejectsBadFramesWithoutStateChange) {
  SlamOptions o;
  o.warmup = 3;
  o.max_keyframes = 40;
  Slam s(o, std::make_shared<NullOperator>());
  EXPECT_TRUE(s.Track(Frame(0)));
  auto bad = Frame(1, 40, 48);
  EXPECT_NE(InvalidMessage([&] { s.Track(bad); }).find("same size"), std::string::npos);
  bad = Frame(1);
  bad.fx = std::nan("");
  EXPECT_NE(InvalidMessage([&] { s.Track(bad); }).find("finite"), std::string::npos);
  bad = Frame(1);
  bad.fy = 0;
  EXPECT_NE(InvalidMessage([&] { s.Track(bad); }).find("fx/fy"), std::string::npos);
  bad = Frame(1);
  bad.timestamp = -1;
  EXPECT_NE(InvalidMessage([&] { s.Track(bad); }).find("out of order"), std::string::npos);
  bad = Frame(1);
  bad.image = at::zeros({32, 48}, at::kByte);
  EXPECT_NE(InvalidMessage([&] { s.Track(bad); }).find("FrameInput::image"), std::string::npos);
  EXPECT_EQ(InvalidMessage([&] { s.Track(Frame(1)); }), "");
  auto r = s.Finish();
  EXPECT_EQ(r.poses_cw.size(), 2u);
}

TEST(Slam, StopFlagCancels) {
  SlamOptions o;
  o.warmup = 3;
  o.max_keyframes = 40;
  std::atomic<bool> stop{false};
  int calls = 0;
  auto provider = [](int64_t i) { return Frame(i); };
  auto progress = [&](const SlamProgress& p) {
    ++calls;
    if (p.stage == "track" && p.done == 4) stop = true;
  };
  EXPECT_THROW(RunSlam(o, std::make_shared<NullOperator>(), 10, provider, progress, &stop), Cancelled);
  EXPECT_EQ(calls, 4);
}

// A randomly initialised D3FlowNet as the SLAM builds it, and SLAM options for a few tiny frames.
net::D3FlowNet TinyNet() {
  torch::manual_seed(0);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  return net::D3FlowNet(no);
}

SlamOptions TinySlamOptions() {
  SlamOptions o;
  o.warmup = 3;
  o.max_keyframes = 40;
  o.filter_thresh = 1e-6;  // random weights: make every frame a keyframe
  o.backend_steps1 = 1;
  o.backend_steps2 = 1;
  o.filler_iters = 1;
  return o;
}

TEST(Slam, NetOperatorRunsEndToEnd) {
  net::D3FlowNet model = TinyNet();
  for (bool stereo : {false, true}) {
    SlamOptions o = TinySlamOptions();
    o.mode = stereo ? Mode::kStereo : Mode::kMono;
    o.baseline = 0.1;
    auto op = std::make_shared<NetUpdateOperator>(model, stereo, "cpu");
    auto provider = [&](int64_t i) {
      auto f = Frame(i, 32, 48);
      f.image = (torch::rand({3, 32, 48}) * 255).to(at::kByte);
      if (stereo) f.image_right = f.image.roll(2, 2);
      return f;
    };
    auto r = RunSlam(o, op, 6, provider);
    ASSERT_EQ(r.poses_cw.size(), 6u);
    EXPECT_TRUE(r.initialized);
    for (const auto& p : r.poses_cw)
      for (double v : p) EXPECT_TRUE(std::isfinite(v));
    ASSERT_FALSE(r.keyframes.empty());
    EXPECT_EQ(r.keyframes[0].disps.size(0), 4);
  }
}

// Makes every third frame a keyframe candidate (random weights have no meaningful motion filter), else forwards.
class EveryThird : public UpdateOperator {
 public:
  explicit EveryThird(std::shared_ptr<UpdateOperator> op) : op_(std::move(op)) {}
  std::string name() const override { return op_->name(); }
  EncodedFrame Encode(const FrameInput& f) override { return op_->Encode(f); }
  void Store(const EncodedFrame& e, FrameBuffer& b, int64_t s) override { op_->Store(e, b, s); }
  EncodedFrame ForFiller(const EncodedFrame& e) const override { return op_->ForFiller(e); }
  double MotionMagnitude(const FrameBuffer& b, int64_t ref, const EncodedFrame& e) override {
    (void)op_->MotionMagnitude(b, ref, e);
    return e.index % 3 == 0 ? 1e9 : 0.0;
  }
  EdgeState InitEdges(const FrameBuffer& b, const at::Tensor& ii, const at::Tensor& jj, EdgeCorr corr) override {
    return op_->InitEdges(b, ii, jj, corr);
  }
  UpdateResult Update(const FrameBuffer& b, const at::Tensor& ii, const at::Tensor& jj, const at::Tensor& c1,
                      const at::Tensor& prev, EdgeState& st) override {
    return op_->Update(b, ii, jj, c1, prev, st);
  }

 private:
  std::shared_ptr<UpdateOperator> op_;
};

// The filler's host feature cache: the same poses as re-reading + re-encoding every non-keyframe (bit for bit),
// without calling the provider again for cached frames; past the budget the remaining frames are re-read.
TEST(Slam, FillerCacheGivesTheSamePosesWithoutRereading) {
  net::D3FlowNet model = TinyNet();
  const int64_t n = 24, H = 64, W = 96;
  struct Run {
    std::vector<double> poses;
    int64_t provider_calls = 0;
    SlamStats stats;
  };
  auto run = [&](int64_t cache_mb) {
    SlamOptions o = TinySlamOptions();
    o.filter_thresh = 0.5;
    o.keyframe_thresh = 0;  // keep every candidate
    o.filler_cache_mb = cache_mb;
    Run r;
    auto provider = [&](int64_t i) {
      ++r.provider_calls;
      auto f = Frame(i, H, W);
      torch::manual_seed(200 + uint64_t(i));
      f.image = (torch::rand({3, H, W}) * 255).to(at::kByte);
      return f;
    };
    auto res = RunSlam(o, std::make_shared<EveryThird>(std::make_shared<NetUpdateOperator>(model, false, "cpu")), n,
                       provider);
    for (const auto& p : res.poses_cw) r.poses.insert(r.poses.end(), p.begin(), p.end());
    r.stats = res.stats;
    return r;
  };
  const Run off = run(0), on = run(2048), tight = run(1);
  ASSERT_EQ(off.poses.size(), size_t(7 * n));
  // 8 keyframes (0, 3, ..., 21), 16 non-keyframes; 22 and 23 follow the last keyframe (no keyframe after them).
  EXPECT_GT(off.stats.filler_reread, 10);
  EXPECT_EQ(off.stats.filler_cached, 0);
  EXPECT_EQ(off.provider_calls, n + off.stats.filler_reread);
  EXPECT_EQ(on.stats.filler_reread, 0);
  EXPECT_EQ(on.stats.filler_cached, off.stats.filler_reread);
  EXPECT_EQ(on.provider_calls, n);
  EXPECT_EQ(on.poses, off.poses);
  // 1 MiB holds 21 of the 24 frames' 8x12x128 float feature maps (48 KiB each): the last ones are re-read.
  EXPECT_GT(tight.stats.filler_cached, 0);
  EXPECT_GT(tight.stats.filler_reread, 0);
  EXPECT_EQ(tight.stats.filler_cached + tight.stats.filler_reread, off.stats.filler_reread);
  EXPECT_EQ(tight.poses, off.poses);
}

// The update network over chunks of edges (SlamOptions::operator_edge_chunk): the same run as all edges at once --
// the frontend's, backend's and filler's updates all go through it -- up to float rounding of the smaller
// convolution batches.
TEST(Slam, EdgeChunkGivesTheSamePoses) {
  net::D3FlowNet model = TinyNet();
  const int64_t n = 18, H = 64, W = 96;
  auto run = [&](int64_t chunk, int64_t edge_pixels = 0) {
    SlamOptions o = TinySlamOptions();
    o.filter_thresh = 0.5;
    o.keyframe_thresh = 0;
    o.operator_edge_chunk = chunk;
    o.operator_edge_pixels = edge_pixels;
    const FrameProvider provider = RandomFrames(H, W);
    auto op = std::make_shared<NetUpdateOperator>(model, false, "cpu");
    op->SetEdgeChunk(o.operator_edge_chunk);
    op->SetEdgePixels(o.operator_edge_pixels);
    auto res = RunSlam(o, std::make_shared<EveryThird>(op), n, provider);
    std::vector<double> v;
    for (const auto& p : res.poses_cw) v.insert(v.end(), p.begin(), p.end());
    return v;
  };
  // 64x96 frames: a 8x12 grid of 96 cells, so a budget of 5 * 96 + 50 edge-pixels runs 5 edges at a time.
  const auto all = run(0), by5 = run(5), by1 = run(1), by_px = run(0, 5 * 96 + 50);
  ASSERT_EQ(all.size(), size_t(7 * n));
  ASSERT_EQ(by5.size(), all.size());
  ASSERT_EQ(by1.size(), all.size());
  ASSERT_EQ(by_px.size(), all.size());
  double moved = 0;
  for (size_t k = 0; k < all.size(); ++k) {
    EXPECT_NEAR(by5[k], all[k], 1e-4) << "pose value " << k;
    EXPECT_NEAR(by1[k], all[k], 1e-4) << "pose value " << k;
    EXPECT_EQ(by_px[k], by5[k]) << "pose value " << k;  // the same chunks, so the same floats
    if (k % 7 < 3) moved = std::max(moved, std::abs(all[k]));
  }
  EXPECT_GT(moved, 1e-4);  // the run is not trivially at rest (else equal poses prove nothing)
}

// SlamOptions::frontend_corr = "volume": the frontend's edges keep their correlation volumes (DROID-SLAM's frontend)
// and the run gives the poses of the default on-the-fly correlation to float rounding (mono and stereo, whose (i, i)
// edges take the right fmaps), while the frontend graph's edge state grows by exactly one volume pyramid per edge
// (a run that ignored the option would keep the alt state's size). The backend and filler stay alt either way.
// frontend_corr = "hybrid" (level 0 on the fly, levels 1..3 stored): the same poses within the same tolerance, and
// the state grows by exactly the volume pyramid's levels 1..3 per edge.
TEST(Slam, FrontendCorrVolumeGivesTheSamePoses) {
  net::D3FlowNet model = TinyNet();
  const int64_t n = 18, H = 64, W = 96, hw = (H / 8) * (W / 8);
  // Per edge: the alt state (GRU state 128 x hw, F_d and mask logits 2 x hw each, float32) and a 8x12 volume
  // pyramid (8x12, 4x6, 2x3, 1x1 target maps per source pixel).
  const int64_t alt_edge = (128 + 2 + 2) * hw * 4, vol_edge = hw * (96 + 24 + 6 + 1) * 4;
  const int64_t hyb_edge = hw * (24 + 6 + 1) * 4;  // levels 1..3 only
  ASSERT_EQ(FrontendHybridBytesPerEdge(H / 8, W / 8), hyb_edge);
  for (bool stereo : {false, true}) {
    SCOPED_TRACE(stereo ? "stereo" : "mono");
    auto run = [&](const std::string& corr, SlamStats* stats) {
      SlamOptions o = TinySlamOptions();
      o.filter_thresh = 0.5;
      o.keyframe_thresh = 0;
      o.mode = stereo ? Mode::kStereo : Mode::kMono;
      o.baseline = 0.1;
      o.frontend_corr = corr;
      const FrameProvider frames = RandomFrames(H, W);
      const FrameProvider provider = [&](int64_t i) {
        auto f = frames(i);
        if (stereo) f.image_right = f.image.roll(2, 2);
        return f;
      };
      auto res = RunSlam(o, std::make_shared<EveryThird>(std::make_shared<NetUpdateOperator>(model, stereo, "cpu")),
                         n, provider);
      *stats = res.stats;
      std::vector<double> v;
      for (const auto& p : res.poses_cw) v.insert(v.end(), p.begin(), p.end());
      return v;
    };
    SlamStats sa, sv, su, sh;
    const auto alt = run("alt", &sa), vol = run("volume", &sv), au = run("auto", &su), hyb = run("hybrid", &sh);
    ASSERT_EQ(alt.size(), size_t(7 * n));
    // auto (the default) on this 8x12 grid (a 48 KB volume per edge, far under 16 MiB) stores volumes:
    // the same poses and edge state as volume, bit for bit (the same code path).
    EXPECT_EQ(au, vol);
    EXPECT_EQ(su.frontend_state_peak_bytes, sv.frontend_state_peak_bytes);
    ASSERT_EQ(vol.size(), alt.size());
    ASSERT_EQ(hyb.size(), alt.size());
    double moved = 0, diff = 0, diff_h = 0;
    for (size_t k = 0; k < alt.size(); ++k) {
      EXPECT_NEAR(vol[k], alt[k], 1e-4 * std::max(1.0, std::abs(alt[k]))) << "pose value " << k;
      EXPECT_NEAR(hyb[k], alt[k], 1e-4 * std::max(1.0, std::abs(alt[k]))) << "hybrid pose value " << k;
      EXPECT_NEAR(hyb[k], vol[k], 1e-4 * std::max(1.0, std::abs(vol[k]))) << "hybrid pose value " << k;
      diff = std::max(diff, std::abs(vol[k] - alt[k]));
      diff_h = std::max(diff_h, std::abs(hyb[k] - alt[k]));
      if (k % 7 < 3) moved = std::max(moved, std::abs(alt[k]));
    }
    std::printf("frontend corr volume vs alt (%s): max pose difference %.3g, frontend state peak %lld vs %lld bytes\n",
                stereo ? "stereo" : "mono", diff, (long long)sv.frontend_state_peak_bytes,
                (long long)sa.frontend_state_peak_bytes);
    std::printf("frontend corr hybrid vs alt (%s): max pose difference %.3g, frontend state peak %lld bytes\n",
                stereo ? "stereo" : "mono", diff_h, (long long)sh.frontend_state_peak_bytes);
    EXPECT_GT(moved, 1e-4);  // the run is not trivially at rest
    EXPECT_EQ(sv.keyframes, sa.keyframes);
    ASSERT_GT(sa.frontend_state_peak_bytes, 0);
    ASSERT_EQ(sa.frontend_state_peak_bytes % alt_edge, 0);
    const int64_t edges = sa.frontend_state_peak_bytes / alt_edge;  // the frontend's largest edge count
    EXPECT_GT(edges, 4);
    EXPECT_EQ(sv.frontend_state_peak_bytes, edges * (alt_edge + vol_edge));
    EXPECT_EQ(sh.keyframes, sa.keyframes);
    EXPECT_EQ(sh.frontend_state_peak_bytes, edges * (alt_edge + hyb_edge));  // levels 1..3 per edge, not level 0
  }
  SlamOptions bad = TinySlamOptions();
  bad.frontend_corr = "stored";
  try {
    bad.Validate();
    ADD_FAILURE() << "frontend_corr = stored was accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::frontend_corr"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("alt | volume | hybrid"), std::string::npos) << e.what();
  }
  SlamOptions good = TinySlamOptions();
  for (const char* v : {"auto", "alt", "volume", "hybrid"}) {
    good.frontend_corr = v;
    EXPECT_NO_THROW(good.Validate()) << v;
  }
  good.frontend_corr = "Hybrid";  // values are case-sensitive
  EXPECT_THROW(good.Validate(), InvalidArgument);
  EXPECT_EQ(SlamOptions().frontend_corr, "auto");  // the default since session 28's GPU measurements
}

// frontend_corr = "auto": FrontendVolumeBytesPerEdge is the size of what ops::CorrPyramid stores for one edge (an
// independent count: the built levels' bytes), and auto stores volumes up to kAutoVolumeMaxBytesPerEdge (16 MiB):
// 240x320 (30x40 grid, 7.6 MB) yes, 240x808 (30x101, 48 MB) no; alt / volume are not resolved by size.
TEST(SlamOptions, FrontendCorrAutoStoresVolumesUpTo16MiBPerEdge) {
  torch::manual_seed(3);
  for (const auto& g : std::vector<std::pair<int64_t, int64_t>>{{8, 12}, {30, 40}, {30, 101}, {15, 20}}) {
    SCOPED_TRACE(std::to_string(g.first) + "x" + std::to_string(g.second));
    const auto f1 = torch::randn({1, 1, 2, g.first, g.second}), f2 = torch::randn({1, 1, 2, g.first, g.second});
    const ops::CorrPyramid pyr(f1, f2);
    int64_t bytes = 0;
    for (const auto& l : pyr.levels()) bytes += l.numel() * int64_t(l.element_size());
    EXPECT_EQ(FrontendVolumeBytesPerEdge(g.first, g.second), bytes);
  }
  EXPECT_NEAR(FrontendVolumeBytesPerEdge(30, 40) / 1e6, 7.608, 0.001);  // 1200 x (1200 + 300 + 70 + 15) x 4
  // frontend_corr = "hybrid": what CorrPyramid stores from first_level 1 (levels 1..3; independent count).
  for (const auto& g : std::vector<std::pair<int64_t, int64_t>>{{8, 12}, {30, 40}, {15, 20}, {9, 11}}) {
    SCOPED_TRACE("hybrid " + std::to_string(g.first) + "x" + std::to_string(g.second));
    const auto f1 = torch::randn({1, 1, 2, g.first, g.second}), f2 = torch::randn({1, 1, 2, g.first, g.second});
    const ops::CorrPyramid pyr(f1, f2, 4, 3, 1);
    int64_t bytes = 0;
    for (const auto& l : pyr.levels()) bytes += l.numel() * int64_t(l.element_size());
    EXPECT_EQ(FrontendHybridBytesPerEdge(g.first, g.second), bytes);
  }
  EXPECT_NEAR(FrontendHybridBytesPerEdge(30, 101) / 1e6, 11.647, 0.001);  // 3030 x (750 + 175 + 36) x 4
  EXPECT_NEAR(FrontendHybridBytesPerEdge(30, 40) / 1e6, 1.848, 0.001);    // 1200 x (300 + 70 + 15) x 4
  SlamOptions o;
  ASSERT_EQ(o.frontend_corr, "auto");
  EXPECT_TRUE(o.FrontendCorrVolume(30, 40));    // 240x320
  EXPECT_TRUE(o.FrontendCorrVolume(30, 53));    // 240x424: 13.3 MB
  EXPECT_FALSE(o.FrontendCorrVolume(30, 101));  // 240x808: 48 MB
  EXPECT_FALSE(o.FrontendCorrVolume(60, 80));   // 480x640: 122 MB
  o.frontend_corr = "alt";
  EXPECT_FALSE(o.FrontendCorrVolume(30, 40));
  o.frontend_corr = "volume";
  EXPECT_TRUE(o.FrontendCorrVolume(30, 101));
  // ResolvedFrontendCorr: auto by size (never hybrid), explicit values as they are.
  o.frontend_corr = "auto";
  EXPECT_EQ(o.ResolvedFrontendCorr(30, 40), "volume");
  EXPECT_EQ(o.ResolvedFrontendCorr(30, 101), "alt");
  o.frontend_corr = "hybrid";
  EXPECT_EQ(o.ResolvedFrontendCorr(30, 40), "hybrid");
  EXPECT_EQ(o.ResolvedFrontendCorr(30, 101), "hybrid");
  EXPECT_FALSE(o.FrontendCorrVolume(30, 101));  // hybrid stores levels 1..3, not whole volumes
  o.frontend_corr = "alt";
  EXPECT_EQ(o.ResolvedFrontendCorr(30, 40), "alt");
}

// net_dtype = "auto" (the default): float16 on a CUDA device with amp off, float32 on the CPU or under amp (the two
// exclude each other); explicit values pass through; Validate accepts auto with amp.
TEST(SlamOptions, NetDtypeAutoIsFloat16OnCudaOnly) {
  SlamOptions o;
  ASSERT_EQ(o.net_dtype, "auto");
  EXPECT_EQ(o.ResolvedNetDtype(), "float32");  // device cpu
  o.device = "cuda";
  EXPECT_EQ(o.ResolvedNetDtype(), "float16");
  o.device = "cuda:1";
  EXPECT_EQ(o.ResolvedNetDtype(), "float16");
  o.amp = "bf16";
  EXPECT_EQ(o.ResolvedNetDtype(), "float32");
  o.device = "cpu";
  EXPECT_NO_THROW(o.Validate());  // auto + amp: auto yields to autocast
  o.amp = "off";
  o.net_dtype = "bfloat16";
  EXPECT_EQ(o.ResolvedNetDtype(), "bfloat16");
  o.device = "cuda";
  o.net_dtype = "float32";
  EXPECT_EQ(o.ResolvedNetDtype(), "float32");
}

// NetUpdateOperator::Update over chunks of edges (the correlation lookup, the per-edge inputs, the network and
// GraphAgg's scatter one chunk at a time) gives the targets, weights, eta, masks and edge state of one pass over
// all edges, up to float summation order; two updates in a row so the second starts from a non-zero F_d and mask
// logits. The stereo case has (i, i) edges that look up the right feature maps.
TEST(NetUpdateOperator, EdgeChunksGiveTheSameUpdate) {
  torch::manual_seed(5);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  no.zero_init_dynamic_heads = false;  // a non-zero F_d and mask increment, so the state's chunks matter too
  net::D3FlowNet model(no);
  const int64_t H = 48, W = 64, h = H / 8, w = W / 8, frames = 5;
  for (bool stereo : {false, true}) {
    SCOPED_TRACE(stereo ? "stereo" : "mono");
    auto op = std::make_shared<NetUpdateOperator>(model, stereo, "cpu");
    FrameBuffer buf(8, h, w, torch::TensorOptions(), at::kFloat);
    for (int64_t i = 0; i < frames; ++i) {
      auto f = RandomFrames(H, W)(i);
      if (stereo) f.image_right = f.image.roll(3, 2);
      op->Store(op->Encode(f), buf, buf.Append(i, f.timestamp));
    }
    // Unsorted sources shared across chunk borders; (i, i) edges only in stereo.
    std::vector<int64_t> vi{0, 1, 2, 1, 3, 4, 0, 2, 3}, vj{1, 0, 3, 2, 4, 3, 2, 1, 1};
    if (stereo) {
      vi.insert(vi.end(), {2, 0, 4});
      vj.insert(vj.end(), {2, 0, 4});
    }
    auto ii = torch::tensor(vi, torch::kLong), jj = torch::tensor(vj, torch::kLong);
    const int64_t e = ii.size(0);
    torch::manual_seed(6);
    auto coords1 = geo::CoordsGrid(h, w, torch::TensorOptions()).unsqueeze(0) + torch::randn({e, h, w, 2});
    auto prev = coords1 + 0.5 * torch::randn({e, h, w, 2});
    auto run = [&](int64_t chunk) {
      op->SetEdgeChunk(chunk);
      EdgeState st = op->InitEdges(buf, ii, jj, EdgeCorr::kAlt);
      UpdateResult r = op->Update(buf, ii, jj, coords1, prev, st);
      r = op->Update(buf, ii, jj, coords1 + 0.1, r.target, st);
      return std::make_pair(r, st);
    };
    const auto ref = run(0);
    EXPECT_GT(ref.second.at(1).abs().max().item<double>(), 0.0);  // F_d is not all zero
    for (int64_t chunk : {int64_t(1), int64_t(3), e}) {
      const auto got = run(chunk);
      EXPECT_EQ(got.second.size(), ref.second.size()) << "chunk " << chunk;
      ExpectSameUpdate(got, ref, 1e-5, "chunk " + std::to_string(chunk));
    }
    op->SetEdgeChunk(0);
  }
}

// InitEdges' corr = kVolume (SlamOptions::frontend_corr = "volume"): the state carries each edge's volume pyramid
// (float32 [E, h, w, h >> l, w >> l], the right fmaps for (i, i) edges), Update looks it up instead of building the
// on-the-fly pyramid, leaves those entries as they are (the factor graph then copies nothing back), and gives the
// targets, weights, eta, masks and GRU state of the alt path to float rounding -- whole and in edge chunks, two
// updates in a row (a non-zero F_d at the second). kHybrid ("hybrid"): the state carries levels 1..L-1 only (the
// volume's to rounding), level 0 comes from the on-the-fly one-level pyramid, and the update is the same.
TEST(NetUpdateOperator, CorrVolumeStateGivesTheSameUpdate) {
  torch::manual_seed(5);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  no.zero_init_dynamic_heads = false;  // a non-zero F_d, so the second lookup is off the grid
  net::D3FlowNet model(no);
  const int64_t H = 48, W = 72, h = H / 8, w = W / 8, frames = 5;  // 6x9: odd pooled sizes
  for (bool stereo : {false, true}) {
    SCOPED_TRACE(stereo ? "stereo" : "mono");
    auto op = std::make_shared<NetUpdateOperator>(model, stereo, "cpu");
    FrameBuffer buf(8, h, w, torch::TensorOptions(), at::kFloat);
    for (int64_t i = 0; i < frames; ++i) {
      auto f = RandomFrames(H, W)(i);
      if (stereo) f.image_right = f.image.roll(3, 2);
      op->Store(op->Encode(f), buf, buf.Append(i, f.timestamp));
    }
    std::vector<int64_t> vi{0, 1, 2, 1, 3, 4, 0, 2}, vj{1, 0, 3, 2, 4, 3, 2, 1};
    if (stereo) {
      vi.insert(vi.end(), {2, 0});
      vj.insert(vj.end(), {2, 0});
    }
    auto ii = torch::tensor(vi, torch::kLong), jj = torch::tensor(vj, torch::kLong);
    const int64_t e = ii.size(0);
    torch::manual_seed(6);
    auto coords1 = geo::CoordsGrid(h, w, torch::TensorOptions()).unsqueeze(0) + torch::randn({e, h, w, 2});
    auto prev = coords1 + 0.5 * torch::randn({e, h, w, 2});
    auto run = [&](EdgeCorr corr, int64_t chunk) {
      op->SetEdgeChunk(chunk);
      EdgeState st = op->InitEdges(buf, ii, jj, corr);
      const size_t stored = corr == EdgeCorr::kVolume   ? size_t(no.corr_levels)
                            : corr == EdgeCorr::kHybrid ? size_t(no.corr_levels - 1)
                                                        : size_t(0);
      EXPECT_EQ(st.size(), 3 + stored);
      const EdgeState before = st;
      UpdateResult r = op->Update(buf, ii, jj, coords1, prev, st);
      r = op->Update(buf, ii, jj, coords1 + 0.1, r.target, st);
      for (size_t k = 3; k < st.size(); ++k) EXPECT_TRUE(st[k].is_same(before[k])) << "volume level " << k - 3;
      EXPECT_FALSE(st[0].is_same(before[0]));  // the GRU state is replaced, not written in place
      op->SetEdgeChunk(0);
      return std::make_pair(r, st);
    };
    const auto ref = run(EdgeCorr::kAlt, 0);
    const auto vol = run(EdgeCorr::kVolume, 0);
    const auto hyb = run(EdgeCorr::kHybrid, 0);
    for (int64_t l = 0; l < no.corr_levels; ++l) {
      const auto& lv = vol.second[size_t(3 + l)];
      EXPECT_EQ(lv.sizes(), (std::vector<int64_t>{e, h, w, h >> l, w >> l}));
      EXPECT_EQ(lv.scalar_type(), at::kFloat);
    }
    // Hybrid (SlamOptions::frontend_corr = "hybrid"): levels 1..L-1 only, the volume's levels 1.. to rounding.
    for (int64_t l = 1; l < no.corr_levels; ++l) {
      const auto& lv = hyb.second[size_t(3 + l - 1)];
      EXPECT_EQ(lv.sizes(), (std::vector<int64_t>{e, h, w, h >> l, w >> l}));
      EXPECT_EQ(lv.scalar_type(), at::kFloat);
      EXPECT_TRUE(torch::allclose(lv, vol.second[size_t(3 + l)], 1e-5, 1e-5)) << "hybrid level " << l;
    }
    // A stereo edge's volume is its frame's left fmap against its right one (edge 8 = (2, 2)).
    if (stereo) {
      ops::CorrPyramid p(buf.Feature("fmap")[2].view({1, 1, -1, h, w}),
                         buf.Feature("fmap_right")[2].view({1, 1, -1, h, w}), no.corr_levels, no.corr_radius);
      EXPECT_TRUE(torch::allclose(vol.second[3][8], p.levels()[0][0], 1e-5, 1e-6));
    }
    EXPECT_GT(ref.second.at(1).abs().max().item<double>(), 0.0);  // F_d is not all zero
    for (EdgeCorr corr : {EdgeCorr::kVolume, EdgeCorr::kHybrid})
      for (int64_t chunk : {int64_t(0), int64_t(3)}) {
        SCOPED_TRACE(corr == EdgeCorr::kVolume ? "volume" : "hybrid");
        const auto got = chunk == 0 ? (corr == EdgeCorr::kVolume ? vol : hyb) : run(corr, chunk);
        ExpectSameUpdate(got, ref, 1e-5, "chunk " + std::to_string(chunk));
      }
    // The volume and hybrid paths really ran: their stored levels swapped for another edge's move the result.
    EdgeState st0 = op->InitEdges(buf, ii, jj, EdgeCorr::kAlt);
    const UpdateResult right = op->Update(buf, ii, jj, coords1, prev, st0);
    for (EdgeCorr corr : {EdgeCorr::kVolume, EdgeCorr::kHybrid}) {
      EdgeState st = op->InitEdges(buf, ii, jj, corr);
      for (size_t k = 3; k < st.size(); ++k) st[k] = st[k].roll(1, 0);
      const UpdateResult wrong = op->Update(buf, ii, jj, coords1, prev, st);
      EXPECT_GT((wrong.target - right.target).abs().max().item<double>(), 1e-4)
          << (corr == EdgeCorr::kVolume ? "volume" : "hybrid");
    }
  }
}

// The motion filter's iterated statistic (SlamOptions::filter_iters) against k Updates of the SLAM's own path on the
// one edge (ref -> new frame) with coords1 set to each target: the same flow up to float summation (the filter's
// full correlation volume vs the update's on-the-fly lookup). k = 1 is DROID's |delta|, unchanged.
TEST(NetUpdateOperator, IteratedMotionMagnitudeIsKUpdatesOnOneEdge) {
  torch::manual_seed(11);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  net::D3FlowNet model(no);
  const int64_t H = 48, W = 64, h = H / 8, w = W / 8;
  auto op = std::make_shared<NetUpdateOperator>(model, false, "cpu");
  FrameBuffer buf(4, h, w, torch::TensorOptions(), at::kFloat);
  auto frames = RandomFrames(H, W);
  op->Store(op->Encode(frames(0)), buf, buf.Append(0, 0.0));
  auto f1 = frames(1);
  EncodedFrame e1 = op->Encode(f1);
  op->Store(e1, buf, buf.Append(1, f1.timestamp));
  auto ii = torch::tensor(std::vector<int64_t>{0}, torch::kLong), jj = torch::tensor(std::vector<int64_t>{1}, torch::kLong);
  auto coords0 = geo::CoordsGrid(h, w, torch::TensorOptions()).unsqueeze(0);
  std::vector<double> got;
  for (int64_t k : {int64_t(1), int64_t(2), int64_t(4)}) {
    op->SetMotionIterations(k);
    const double m = op->MotionMagnitude(buf, 0, e1);
    EdgeState st = op->InitEdges(buf, ii, jj, EdgeCorr::kAlt);
    at::Tensor c1 = coords0.clone();
    for (int64_t it = 0; it < k; ++it) c1 = op->Update(buf, ii, jj, c1, c1, st).target;
    const double ref = (c1 - coords0).norm(2, -1).mean().item<double>();
    std::printf("motion filter, %lld iterations: %.6f px (reference %.6f)\n", (long long)k, m, ref);
    EXPECT_NEAR(m, ref, 1e-4 * std::max(1.0, ref)) << k << " iterations";
    got.push_back(m);
  }
  EXPECT_GT(std::abs(got[1] - got[0]), 1e-3);  // iterating changes the statistic
  EXPECT_THROW(op->SetMotionIterations(0), InvalidArgument);
  op->SetMotionIterations(1);
  EXPECT_DOUBLE_EQ(op->MotionMagnitude(buf, 0, e1), got[0]);
}

// `bench-slam --profile` splits every DBA call into its host-side layout, its steps and the write-back, so that a
// host sync is charged to one of them; the parts run at most once per call and lie inside the call's time.
TEST(Slam, ProfileSplitsEveryDbaCallIntoSetupStepsAndWrite) {
  net::D3FlowNet model = TinyNet();
  const int64_t n = 12, H = 64, W = 96;
  SlamOptions o = TinySlamOptions();
  o.filter_thresh = 0.5;
  o.keyframe_thresh = 0;
  const FrameProvider provider = RandomFrames(H, W);
  auto op = std::make_shared<NetUpdateOperator>(model, false, "cpu");
  profile::Reset();
  profile::Enable(false);
  RunSlam(o, std::make_shared<EveryThird>(op), n, provider);
  profile::Disable();
  int checked = 0;
  std::map<std::string, profile::StageTime> m;
  for (const auto& st : profile::Snapshot()) m[st.stage] = st;
  for (const auto& [name, st] : m) {
    if (name.size() < 4 || name.compare(name.size() - 4, 4, "/dba") != 0) continue;
    for (const char* part : {"/setup", "/steps", "/write"}) {
      auto it = m.find(name + part);
      ASSERT_NE(it, m.end()) << name << part << " missing";
      // setup runs in every call; steps and write not in a call that found no edges inside its window
      if (std::string(part) == "/setup") EXPECT_EQ(it->second.calls, st.calls) << name << part;
      EXPECT_GT(it->second.calls, 0) << name << part;
      EXPECT_LE(it->second.calls, st.calls) << name << part;
      EXPECT_LE(it->second.seconds, st.seconds + 1e-9) << name << part;
      EXPECT_GT(it->second.ops, 0) << name << part;
    }
    ++checked;
  }
  EXPECT_GT(checked, 0) << "no dba stage was profiled";
  profile::Reset();
}

TEST(Slam, NetOperatorEtaMaskOverride) {
  // eta_mask < 0 keeps the network's eta (10); an explicit 10 must give the same run, 0 (the BA ignores M_d, which
  // starts at sigmoid(0) = 0.5 everywhere) a different one.
  net::D3FlowNet model = TinyNet();
  const SlamOptions o = TinySlamOptions();
  auto run = [&](double eta) {
    torch::manual_seed(1);
    auto provider = [](int64_t i) {
      auto f = Frame(i, 32, 48);
      torch::manual_seed(100 + uint64_t(i));
      f.image = (torch::rand({3, 32, 48}) * 255).to(at::kByte);
      return f;
    };
    auto r = RunSlam(o, std::make_shared<NetUpdateOperator>(model, false, "cpu", eta), 6, provider);
    std::vector<double> v;
    for (const auto& p : r.poses_cw) v.insert(v.end(), p.begin(), p.end());
    return v;
  };
  const auto base = run(-1), ten = run(10), zero = run(0);
  ASSERT_EQ(base.size(), 42u);
  double d10 = 0, d0 = 0;
  for (size_t k = 0; k < base.size(); ++k) {
    d10 = std::max(d10, std::abs(base[k] - ten[k]));
    d0 = std::max(d0, std::abs(base[k] - zero[k]));
  }
  EXPECT_EQ(d10, 0.0);
  EXPECT_GT(d0, 1e-6);
}

}  // namespace
}  // namespace slam
}  // namespace d3flow
