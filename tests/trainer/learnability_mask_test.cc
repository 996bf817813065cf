// Issue 16 item 1 on the CPU: the learnability probe (trainer/overfit.h, `d3flow overfit`) on a tiny clip with
// movers must show the dynamic mask learning the movers (IoU >= 0.5), a static-flow EPE below 1 px of the 1/8
// grid and a pose error of the DBA output well below the epipolar init's -- with a training loader that never
// reads ground truth. The clip is held-out street 903 of scripts/heldout_probe.sh, made through the same library
// calls as `d3flow synth --scene street --dynamic-objects 3 --frames 24 --width 256 --height 192 --seed 903 --mono
// --layout pointodyssey` and `d3flow prepare pointodyssey --resize 128x96 --window 6 --prior object --flow-lo 0.5
// --min-parallax 0.1 --min-inliers 20` (OpenCV's epipolar init; the object prior of this clip is the movers), and
// training starts from the bundled weights (the single models/*.pt) with the session-22 mask recipe
// `--w-prior 5 --w-dyn 0.1 --w-target 1 --lr 5e-4`, with a longer warm-up (docs/training.md §11). The EPE and
// pose bars already hold for the bundled weights before any step (0.32 px, 1.1 deg / 6 %); here they check that
// training the mask does not cost the flow and the poses.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "dataloader/prepare.h"
#include "dataloader/synth.h"
#include "dataloader/synth_io.h"
#include "tests/trainer/train_test_util.h"
#include "trainer/overfit.h"

namespace d3flow {
namespace train {
namespace {

using testing::ScratchDir;

// The single *.pt under the source tree's models/ (its name changes between sessions); "" when there is none or
// more than one.
std::string BundledWeights() {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(D3FLOW_SOURCE_DIR) / "models";
  std::vector<std::string> found;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
    if (it->is_regular_file() && it->path().extension() == ".pt") found.push_back(it->path().string());
  return found.size() == 1 ? found.front() : std::string();
}

// Held-out street clip 903 (3 movers) as scripts/heldout_probe.sh makes it: `synth` at 256x192, 24 frames, then
// `prepare` at 128x96 with the pair thresholds for small frames. Returns the shard path.
std::string MakeStreetClip(const std::string& dir) {
  data::SynthOptions so;  // `d3flow synth`'s defaults, then its flags
  so.scene = data::SynthOptions::Scene::kStreet;
  so.num_dynamic_objects = 3;
  so.num_frames = 24;
  so.width = 256, so.height = 192;
  so.seed = 903;
  so.stereo = false;
  so.threads = 1;
  so.Validate();
  data::SynthWriteOptions w;
  w.layout = data::DatasetKind::kPointOdyssey;
  data::WriteSynthDataset(data::SynthScene(so), dir + "/s903", w);
  data::PrepareOptions po;
  po.kind = data::DatasetKind::kPointOdyssey;
  po.input = dir + "/s903";
  po.output = dir + "/h903.h5";
  po.prior = "object";
  po.width = 128, po.height = 96;
  po.pairs.window = 6;
  po.pairs.flow_lo = 0.5;
  po.pairs.min_parallax_deg = 0.1;
  po.pairs.min_inliers = 20;
  po.jobs = 1;
  po.progress = false;
  data::RunPrepare(po);
  return po.output;
}

// The probe's options: 6 frames, 4 update iterations, measured every 5 steps, 1 thread (2 threads beside -j2 work
// spin: 5x the CPU time, measured). The OneCycle warm-up is 20 % of the steps (`--pct-start 0.2`): with the default
// 5 % a 40-step run is at the full lr from step 1, and the first Adam steps knock the bundled weights' pose error
// from 1.1 deg / 6 % of |t| to 3-4.5 deg / 40-60 % (above half the init's, so the pose checks below fail; measured).
OverfitOptions ProbeOptions(const std::string& shard, const std::string& weights, int64_t steps, double w_prior) {
  OverfitOptions o;
  o.shards = {ShardSpec{shard, 1.0}};
  o.clip.frames = 6;
  o.model.iters = 4;
  o.init = weights;
  o.steps = steps;
  o.lr = 5e-4;
  o.pct_start = 0.2;
  o.loss_options.w_prior = w_prior;
  o.loss_options.w_dyn = 0.1;
  o.loss_options.w_target = 1.0;
  o.device = "cpu";
  o.threads = 1;
  o.progress = false;
  o.measure_every = 5;
  return o;
}

void Print(const char* label, const LearnMeasure& m) {
  std::printf("  %-6s EPE %.3f px (1/8 grid) = %.2f px; pose %.2f deg / %.1f %% of |t|; mask IoU %.3f (M_d movers "
              "%.3f, elsewhere %.3f)\n",
              label, m.epe8, m.epe_px, m.rot_deg, 100.0 * m.trans_rel, m.mask_iou, m.mask_mean_dynamic,
              m.mask_mean_static);
}

TEST(Learnability, MaskLearnsTheMoversOnAStreetClip) {
  if (!HaveD3FlowNet()) GTEST_SKIP() << "d3flow_net is not part of this build";
  const std::string weights = BundledWeights();
  ASSERT_FALSE(weights.empty()) << "expected exactly one models/*.pt under " << D3FLOW_SOURCE_DIR;
  ScratchDir dir("learnmask");
  const auto t0 = std::chrono::steady_clock::now();
  const std::string shard = MakeStreetClip(dir.path);
  const double prep_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  // 40 steps (measured, session 23, 2-core CPU, 1 thread, 129 s CPU time, d3flow_h200_run16a.pt): IoU 0 -> 0.593,
  // EPE 0.701 (init) -> 0.139 px of the 1/8 grid, pose 4.81 deg / 55.1 % (init) -> 1.25 deg / 11.4 %; the same
  // numbers on every run. 30 steps reach only IoU 0.510. The check can fail: this test built with w_prior 0.05 (the
  // paper's lambda_3, `--w-prior 0.05`) fails the IoU check alone, at 0.000 (M_d 0.999 on the movers; EPE 0.094 px,
  // 1.27 deg / 11.1 %).
  const int64_t steps = 40;
  OverfitOptions o = ProbeOptions(shard, weights, steps, /*w_prior=*/5.0);
  o.log_csv = dir.path + "/overfit.csv";
  OverfitResult r = RunOverfit(o);
  ASSERT_FALSE(r.records.empty());
  const LearnMeasure &i = r.init, &first = r.records.front().m, &last = r.records.back().m;
  std::printf("learnability (street 903, 128x96, 6 frames, 4 iters, %lld steps from %s, --w-prior %g --w-dyn 0.1 "
              "--w-target 1 --lr 5e-4 --pct-start 0.2; clip made in %.1f s, %.2f s/step):\n",
              static_cast<long long>(steps), std::filesystem::path(weights).filename().c_str(), o.loss_options.w_prior,
              prep_s, r.seconds_per_step);
  Print("init", i);
  Print("step 0", first);
  Print("last", last);
  std::printf("  loss %.3f -> %.3f; ground-truth reads by the training loader: %lld\n", r.records.front().loss,
              r.records.back().loss, static_cast<long long>(r.gt_reads_by_training));

  EXPECT_EQ(r.gt_reads_by_training, 0);
  ASSERT_FALSE(std::isnan(last.mask_iou)) << "the clip should have GT movers";
  EXPECT_GE(last.mask_iou, 0.5) << "the mask should mark the movers";
  EXPECT_LT(last.epe8, 1.0);
  EXPECT_LT(last.rot_deg, 0.5 * i.rot_deg);
  EXPECT_LT(last.trans_rel, 0.5 * i.trans_rel);
  EXPECT_LT(r.records.back().loss, r.records.front().loss);
}

}  // namespace
}  // namespace train
}  // namespace d3flow
