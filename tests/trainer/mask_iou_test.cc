// `d3flow mask-iou` (trainer/mask_iou.h): the IoU against brute force; the measurement's plumbing (clip crop, each
// edge's source frame, per-sequence means) with a model whose mask is known -- the ground truth itself scores 1,
// its complement 0, all-static 0 with predicted share 0 --; the real model runs; the clip loader never opens gt/;
// a shard without masks is refused naming it.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "common/error.h"
#include "dataloader/shard.h"
#include "tests/trainer/train_test_util.h"
#include "trainer/mask_iou.h"

namespace d3flow {
namespace train {
namespace {

using testing::ScratchDir;
using testing::WriteSynthShard;

TEST(MaskIou, MatchesBruteForce) {
  torch::manual_seed(3);
  for (int t = 0; t < 5; ++t) {
    const at::Tensor a = torch::rand({3, 7, 9}) < 0.3, b = torch::rand({3, 7, 9}) < 0.5;
    int64_t inter = 0, uni = 0;
    auto pa = a.accessor<bool, 3>(), pb = b.accessor<bool, 3>();
    for (int i = 0; i < 3; ++i)
      for (int y = 0; y < 7; ++y)
        for (int x = 0; x < 9; ++x) inter += pa[i][y][x] && pb[i][y][x], uni += pa[i][y][x] || pb[i][y][x];
    EXPECT_NEAR(MaskIoU(a, b), double(inter) / double(uni), 1e-12);
  }
  EXPECT_TRUE(std::isnan(MaskIoU(torch::zeros({4}, torch::kBool), torch::zeros({4}, torch::kBool))));
}

// Mask logits from the shard's own GT dynamic masks (centre-cropped like the loader): +10 static, -10 dynamic, or
// the complement, or everything static.
class KnownMaskModel : public Model {
 public:
  enum Kind { kTruth, kComplement, kAllStatic };
  KnownMaskModel(const std::string& shard, Kind k) : reader_(shard), kind_(k) {}
  torch::nn::Module& module() override { return module_; }
  std::string name() const override { return "known-mask"; }
  std::vector<losses::Estimate> Forward(const Batch& b) override {
    const auto& ref = b.refs.at(0);
    const auto& info = reader_.sequences()[size_t(ref.sequence)];
    const int64_t H = b.clip.images.size(3), W = b.clip.images.size(4);
    const int64_t oy = (info.height - H) / 2, ox = (info.width - W) / 2;
    const data::ShardGroundTruth gt = reader_.OpenGroundTruth(ref.sequence);
    std::vector<at::Tensor> dyn;
    for (int f : ref.frames) {
      const data::ImageU8 m = gt.DynamicMask(f);
      dyn.push_back((torch::from_blob(const_cast<uint8_t*>(m.data.data()), {m.height, m.width}, torch::kUInt8) == 0)
                        .slice(0, oy, oy + H).slice(1, ox, ox + W).to(torch::kFloat32));
    }
    at::Tensor d = torch::stack(dyn).index_select(0, b.clip.ii.cpu());  // [E,H,W] 1 = dynamic
    if (kind_ == kComplement) d = 1.0 - d;
    if (kind_ == kAllStatic) d = torch::zeros_like(d);
    losses::Estimate e;
    e.mask_logits = ((1.0 - 2.0 * d) * 10.0).unsqueeze(0).unsqueeze(-1);  // [1,E,H,W,1]
    return {e};
  }

 private:
  torch::nn::Module module_;
  data::ShardReader reader_;
  Kind kind_;
};

TEST(MaskIou, KnownMasksScoreAsTheyShould) {
  ScratchDir dir("maskiou");
  const std::string shard = dir.path + "/m.h5";
  testing::ShardFixtureOptions f;
  f.dynamic_objects = 2;
  f.height = 52;  // not a multiple of 8: the loader crops 48 rows from the centre
  WriteSynthShard(shard, f);
  MaskIouOptions o;
  o.shard = shard;
  o.clip.frames = 4;
  o.clips_per_sequence = 3;
  o.progress = false;
  o.device = "cpu";
  KnownMaskModel truth(shard, KnownMaskModel::kTruth), comp(shard, KnownMaskModel::kComplement),
      none(shard, KnownMaskModel::kAllStatic);
  const MaskIouResult t = RunMaskIou(o, &truth);
  ASSERT_EQ(t.sequences.size(), 1u);
  EXPECT_EQ(t.sequences[0].clips, 3);
  EXPECT_NEAR(t.sequences[0].iou, 1.0, 1e-12);
  EXPECT_NEAR(t.pooled_iou, 1.0, 1e-12);
  EXPECT_GT(t.sequences[0].gt_fraction, 0.0);
  EXPECT_NEAR(t.sequences[0].predicted_fraction, t.sequences[0].gt_fraction, 1e-12);
  EXPECT_EQ(t.gt_reads_by_loader, 3);  // only the injected model's own reads (one per clip), none by the loader
  EXPECT_NEAR(RunMaskIou(o, &comp).mean_iou, 0.0, 1e-12);
  const MaskIouResult n = RunMaskIou(o, &none);
  EXPECT_NEAR(n.mean_iou, 0.0, 1e-12);
  EXPECT_NEAR(n.sequences[0].predicted_fraction, 0.0, 1e-12);
}

TEST(MaskIou, RealModelRunsAndNoMasksIsAnError) {
  ScratchDir dir("maskiou_real");
  const std::string shard = dir.path + "/m.h5";
  testing::ShardFixtureOptions f;
  f.dynamic_objects = 2;
  WriteSynthShard(shard, f);
  MaskIouOptions o;
  o.shard = shard;
  o.model.kind = "tiny";
  o.model.iters = 2;
  o.clip.frames = 4;
  o.clips_per_sequence = 2;
  o.progress = false;
  o.device = "cpu";
  const MaskIouResult r = RunMaskIou(o);
  ASSERT_EQ(r.sequences.size(), 1u);
  EXPECT_EQ(r.gt_reads_by_loader, 0);
  EXPECT_TRUE(std::isfinite(r.pooled_iou));
  EXPECT_GE(r.pooled_iou, 0.0);
  EXPECT_LE(r.pooled_iou, 1.0);
  testing::ShardFixtureOptions s = f;
  s.dynamic_objects = 0;
  const std::string still = dir.path + "/s.h5";
  WriteSynthShard(still, s);  // no movers: gt/ has a dynamic mask of zeros -> IoU n/a, shares 0
  o.shard = still;
  const MaskIouResult z = RunMaskIou(o);
  EXPECT_TRUE(std::isnan(z.sequences[0].iou));
  EXPECT_EQ(z.sequences[0].gt_fraction, 0.0);
  o.shard = dir.path + "/missing.h5";
  EXPECT_THROW(RunMaskIou(o), IoError);
}

}  // namespace
}  // namespace train
}  // namespace d3flow
