// The learnability probe (trainer/overfit.h): its ground-truth measurements against hand-made cases, and the
// overfit of D3FlowNet's self-supervised objective on one tiny synthetic clip (CPU): the static-flow EPE, the
// pose error of the DBA output and the loss must go down from the initialisation, and the training loader must
// never open gt/.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdio>

#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "tests/trainer/train_test_util.h"
#include "trainer/overfit.h"

namespace d3flow {
namespace train {
namespace {

using testing::ScratchDir;
using testing::WriteSynthShard;

// A GT clip from the loader (ground truth on), to feed the measurement with known answers.
Batch GtClip(const std::string& shard, int frames) {
  ClipOptions co;
  co.frames = frames;
  co.augment.enabled = false;
  ClipLoader l({ShardSpec{shard, 1.0}}, co, 0, /*read_ground_truth=*/true);
  return l.Load({0});
}

// Writes the synthetic fixture shard (with `dynamic_objects` movers) into `dir` and loads its first GT clip.
Batch FixtureClip(const std::string& dir, int dynamic_objects, int frames) {
  const std::string shard = dir + "/s.h5";
  testing::ShardFixtureOptions f;
  f.dynamic_objects = dynamic_objects;
  WriteSynthShard(shard, f);
  return GtClip(shard, frames);
}

TEST(OverfitMeasure, GroundTruthScoresZeroAndPerturbationsScore) {
  ScratchDir dir("ovm");
  Batch b = FixtureClip(dir.path, 2, 4);
  ASSERT_TRUE(b.gt_dynamic.defined());
  ASSERT_GT(b.gt_dynamic.sum().item<double>(), 0) << "the fixture should contain moving pixels";
  const auto& c = b.clip;
  // Estimate = ground truth, scaled (mono scale is free): zero error. Logits: +10 static, -10 dynamic (GT).
  at::Tensor gp = b.gt_poses.clone();
  at::Tensor scaled = gp.clone();
  scaled.slice(-1, 0, 3).mul_(0.5);
  at::Tensor logits = (1.0 - 2.0 * b.gt_dynamic.index_select(1, c.ii)).unsqueeze(-1).mul(10.0);
  LearnMeasure m = MeasureAgainstGroundTruth(scaled, b.gt_disps * 2.0, logits, c.intrinsics, c.ii, c.jj, gp,
                                             b.gt_disps, b.gt_dynamic);
  EXPECT_LT(m.epe_px, 1e-3);
  EXPECT_LT(m.static_epe_movers_px, 1e-3);  // the GT's static flow on the movers too
  EXPECT_LT(m.rot_deg, 1e-3);
  EXPECT_LT(m.trans_m, 1e-6);
  EXPECT_NEAR(m.mask_iou, 1.0, 1e-9);
  // Mean M_d: sigmoid(-10) on the movers, sigmoid(10) elsewhere (brute force over the same pixels).
  EXPECT_NEAR(m.mask_mean_dynamic, 1.0 / (1.0 + std::exp(10.0)), 1e-6);
  EXPECT_NEAR(m.mask_mean_static, 1.0 / (1.0 + std::exp(-10.0)), 1e-6);
  EXPECT_GT(m.pixels, 0);
  EXPECT_NEAR(m.flow_ratio, 1.0, 1e-4);
  // No motion at all (every frame at frame 0's pose): no static flow, ratio 0.
  at::Tensor still = gp.narrow(1, 0, 1).expand_as(gp).clone();
  LearnMeasure z = MeasureAgainstGroundTruth(still, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj, gp,
                                             b.gt_disps, b.gt_dynamic);
  EXPECT_NEAR(z.flow_ratio, 0.0, 1e-6);
  EXPECT_GT(z.epe_px, 0.1);
  // Wrong depth: EPE > 0; all-dynamic logits: IoU = GT share; a rotated frame: its angle.
  LearnMeasure w = MeasureAgainstGroundTruth(gp, b.gt_disps * 1.5, -logits.abs(), c.intrinsics, c.ii, c.jj, gp,
                                             b.gt_disps, b.gt_dynamic);
  EXPECT_GT(w.epe_px, 0.1);
  EXPECT_GT(w.static_epe_movers_px, 0.1);  // the wrong depth on the movers as well
  EXPECT_NEAR(w.epe8, w.epe_px / 8.0, 1e-12);
  EXPECT_NEAR(w.mask_iou, b.gt_dynamic.index_select(1, c.ii).mean().item<double>() /
                              1.0 /* all predicted dynamic: IoU = |GT| / |all| */, 1e-6);
  EXPECT_NEAR(w.mask_mean_dynamic, 1.0 / (1.0 + std::exp(10.0)), 1e-6);  // -|logits| = -10 everywhere
  EXPECT_NEAR(w.mask_mean_static, 1.0 / (1.0 + std::exp(10.0)), 1e-6);
  // Without a mask: NaN.
  EXPECT_TRUE(std::isnan(z.mask_mean_dynamic));
  EXPECT_TRUE(std::isnan(z.fd_mean_dynamic));
  EXPECT_TRUE(std::isnan(z.art_iou));
  // A dynamic flow of (1.2, 1.6) px (|F_d| = 2) on the GT movers and (0.3, 0.4) px (0.5) elsewhere: the means
  // over each region; M_art (|F_d| > mu) is the GT at mu = 1 (IoU 1), everything at mu = 0.25 (IoU = GT share),
  // nothing at mu = 3 (IoU 0).
  const at::Tensor gdyn = b.gt_dynamic.index_select(1, c.ii).unsqueeze(-1);  // [B,E,H,W,1]
  const at::Tensor dir2 = torch::tensor({0.6, 0.8}, gdyn.options());
  const at::Tensor fd = (gdyn * 2.0 + (1.0 - gdyn) * 0.5) * dir2;
  for (const auto& [mu, iou] : std::vector<std::pair<double, double>>{
           {1.0, 1.0}, {0.25, b.gt_dynamic.index_select(1, c.ii).mean().item<double>()}, {3.0, 0.0}}) {
    LearnMeasure f = MeasureAgainstGroundTruth(gp, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj, gp, b.gt_disps,
                                               b.gt_dynamic, at::Tensor(), at::Tensor(), fd, mu);
    EXPECT_NEAR(f.fd_mean_dynamic, 2.0, 1e-6) << "mu " << mu;
    EXPECT_NEAR(f.fd_mean_static, 0.5, 1e-6) << "mu " << mu;
    EXPECT_NEAR(f.art_iou, iou, 1e-6) << "mu " << mu;
  }
  // The target's residual at the 1/8 grid: T8 = S8 + 0.25 (1/8-grid px, = 2 image px) where the cell centre is a
  // mover, + 0.05 (0.4 px) elsewhere; its means per region in image px and [|T - F_s| > 1 px] = the movers (IoU 1).
  const int64_t H = c.images.size(3), W = c.images.size(4);
  const at::Tensor g8 = b.gt_dynamic.index_select(1, c.ii).slice(2, 4, H, 8).slice(3, 4, W, 8).unsqueeze(-1);
  ASSERT_GT(g8.sum().item<double>(), 0) << "the fixture's movers should cover some 8x8 cell centres";
  const at::Tensor s8 = torch::randn({g8.size(0), g8.size(1), g8.size(2), g8.size(3), 2}, g8.options());
  const at::Tensor t8 = s8 + (g8 * 0.25 + (1.0 - g8) * 0.05) * dir2;
  LearnMeasure t = MeasureAgainstGroundTruth(gp, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj, gp, b.gt_disps,
                                             b.gt_dynamic, t8, s8, at::Tensor(), 1.0);
  EXPECT_NEAR(t.tres_mean_dynamic, 2.0, 1e-5);
  EXPECT_NEAR(t.tres_mean_static, 0.4, 1e-5);
  EXPECT_NEAR(t.target_art_iou, 1.0, 1e-9);
  EXPECT_TRUE(std::isnan(w.tres_mean_dynamic)) << "no target given: NaN";
  at::Tensor rot = gp.clone();
  const double a = 0.1;  // rad about z, applied to the last frame
  at::Tensor q = torch::tensor({0.0, 0.0, std::sin(a / 2), std::cos(a / 2)}, torch::kFloat32);
  at::Tensor dq = torch::cat({torch::zeros({3}), q}).view({1, 7});
  rot.select(1, 3).copy_(geo::Mul(geo::Group::kSE3, dq, rot.select(1, 3)));
  LearnMeasure r = MeasureAgainstGroundTruth(rot, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj, gp, b.gt_disps,
                                             b.gt_dynamic);
  EXPECT_NEAR(r.rot_deg, a * 180.0 / M_PI / 3.0, 1e-3);  // one of frames 1..3 off by a
}

TEST(OverfitMeasure, OneEighthGridRatiosOfTargetAndInducedFlow) {
  ScratchDir dir("ovm8");
  Batch b = FixtureClip(dir.path, 0, 4);
  const auto& c = b.clip;
  const int64_t H = c.images.size(3), W = c.images.size(4);
  ASSERT_EQ(H % 8, 0);
  ASSERT_EQ(W % 8, 0);
  // The GT static flow at the 1/8 cell centres, in 1/8-grid px: ratio 1; half of it: 0.5; none given: NaN.
  const at::Tensor gd = torch::where(b.gt_disps > 0, b.gt_disps, torch::ones_like(b.gt_disps));
  const at::Tensor fg = std::get<0>(geo::InducedFlow(b.gt_poses, gd, c.intrinsics, c.ii, c.jj));
  const at::Tensor g8 = fg.slice(2, 4, H, 8).slice(3, 4, W, 8) / 8.0;
  LearnMeasure m = MeasureAgainstGroundTruth(b.gt_poses, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj,
                                             b.gt_poses, b.gt_disps, b.gt_dynamic, g8 * 0.5, g8);
  EXPECT_NEAR(m.target_ratio8, 0.5, 1e-5);
  EXPECT_NEAR(m.static_ratio8, 1.0, 1e-5);
  LearnMeasure n = MeasureAgainstGroundTruth(b.gt_poses, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj,
                                             b.gt_poses, b.gt_disps, b.gt_dynamic);
  EXPECT_TRUE(std::isnan(n.target_ratio8));
  EXPECT_TRUE(std::isnan(n.static_ratio8));
  // A map of the wrong size is not measured (NaN), not misread.
  LearnMeasure s8 = MeasureAgainstGroundTruth(b.gt_poses, b.gt_disps, at::Tensor(), c.intrinsics, c.ii, c.jj,
                                              b.gt_poses, b.gt_disps, b.gt_dynamic, g8.slice(2, 0, 1));
  EXPECT_TRUE(std::isnan(s8.target_ratio8));
}

TEST(Overfit, D3FlowNetLearnsOneClipLabelFree) {
  if (!HaveD3FlowNet()) GTEST_SKIP() << "d3flow_net is not part of this build";
  ScratchDir dir("overfit");
  const std::string shard = dir.path + "/s.h5";
  testing::ShardFixtureOptions f;
  f.width = 128, f.height = 96, f.frames = 8, f.dynamic_objects = 1;
  WriteSynthShard(shard, f);
  OverfitOptions o;
  o.shards = {ShardSpec{shard, 1.0}};
  o.clip.frames = 4;
  o.model.iters = 4;
  o.steps = 60;
  o.lr = 5e-4;
  o.threads = 2;
  o.progress = false;
  o.measure_every = 5;
  o.log_csv = dir.path + "/overfit.csv";
  OverfitResult r = RunOverfit(o);
  ASSERT_FALSE(r.records.empty());
  EXPECT_EQ(r.gt_reads_by_training, 0);
  const LearnMeasure &i = r.init, &first = r.records.front().m, &last = r.records.back().m;
  std::printf("overfit (D3FlowNet, 128x96, 4 frames, 4 iters, %lld steps, %.2f s/step): EPE(1/8) init %.3f, step 0 "
              "%.3f, last %.3f; trans init %.4f m, step 0 %.4f, last %.4f; rot init %.3f, last %.3f deg; loss %.4f "
              "-> %.4f; IoU %.3f\n",
              static_cast<long long>(o.steps), r.seconds_per_step, i.epe8, first.epe8, last.epe8, i.trans_m,
              first.trans_m, last.trans_m, i.rot_deg, last.rot_deg, r.records.front().loss, r.records.back().loss,
              last.mask_iou);
  EXPECT_LT(r.records.back().loss, r.records.front().loss);
  EXPECT_LT(last.epe8, 0.5 * i.epe8);
  EXPECT_LT(last.trans_m, 0.5 * i.trans_m);
}

}  // namespace
}  // namespace train
}  // namespace d3flow
