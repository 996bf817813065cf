// Readers: warping frame i into j with ground-truth depth and pose beats the identity warp by far (axes, pose
// direction, intrinsics); layout errors name the file.
#include <gtest/gtest.h>

#include "common/error.h"
#include "dataloader/readers.h"
#include "dataloader/synth_io.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

void CheckWarp(const Sequence& s, const char* what) {
  ASSERT_TRUE(s.has_depth());
  ASSERT_TRUE(s.has_gt_poses());
  for (int i : {0, 2}) {
    const int j = i + 3;
    const auto e = testing::PhotometricWarp(s, i, j);
    std::printf("%s %d->%d: photometric error with gt depth+pose %.2f vs identity warp %.2f (%lld px)\n", what, i, j,
                e.warp, e.identity, (long long)e.pixels);
    EXPECT_GT(e.pixels, s.width * s.height / 4);
    EXPECT_LT(e.warp, 0.35 * e.identity);
    EXPECT_GT(e.identity, 5.0);
  }
}

TEST(ReadersTest, TartanAirWarp) {
  testing::ScratchDir dir("ta_warp");
  SynthOptions o;
  o.width = 128;
  o.height = 96;
  o.num_frames = 6;
  o.seed = 5;
  o.motion_scale = 1.5;
  SynthWriteOptions w;
  w.layout = DatasetKind::kTartanAir;
  WriteSynthDataset(SynthScene(o), dir.path + "/P000", w);
  const Sequence s = ReadTartanAir(dir.path + "/P000");
  EXPECT_EQ(s.num_frames, 6);
  EXPECT_TRUE(s.has_right());
  EXPECT_DOUBLE_EQ(s.baseline, 0.25);
  EXPECT_DOUBLE_EQ(s.intrinsics[0].fx, 64.0);
  CheckWarp(s, "tartanair");
  // Stereo: the right camera is +baseline along x; warp left -> right with the same depth.
  Sequence st = s;
  st.load_left = [&](int i) { return i == 1 ? s.Right(0) : s.Left(0); };
  st.gt_poses[1] = PoseToVec7([&] {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = Eigen::Vector3d(-s.baseline, 0, 0);
    return T * PoseFromVec7(s.gt_poses[0]);
  }());
  const auto e = testing::PhotometricWarp(st, 0, 1);
  std::printf("tartanair stereo left->right: %.2f vs identity %.2f\n", e.warp, e.identity);
  EXPECT_LT(e.warp, 0.35 * e.identity);
}

TEST(ReadersTest, PointOdysseyWarp) {
  testing::ScratchDir dir("po_warp");
  SynthOptions o;
  o.width = 128;
  o.height = 96;
  o.num_frames = 6;
  o.seed = 9;
  o.num_dynamic_objects = 2;
  o.motion_scale = 1.5;
  SynthWriteOptions w;
  w.layout = DatasetKind::kPointOdyssey;
  WriteSynthDataset(SynthScene(o), dir.path + "/seq", w);
  const Sequence s = ReadPointOdyssey(dir.path + "/seq");
  EXPECT_EQ(s.num_frames, 6);
  EXPECT_TRUE(s.has_dynamic_mask());
  EXPECT_TRUE(s.has_object_mask());
  CheckWarp(s, "pointodyssey (jpg, 16-bit depth)");
  // Ground-truth flow from the files agrees with the generator.
  const SynthScene sc(o);
  const ImageF32 f = s.Flow(1), g = sc.Render(1).flow;
  double m = 0;
  for (size_t k = 0; k < f.size(); ++k)
    if (std::isfinite(g.data[k])) m = std::max(m, double(std::abs(f.data[k] - g.data[k])));
  EXPECT_LT(m, 1e-6);
}

TEST(ReadersTest, FindSequencesAndErrors) {
  testing::ScratchDir dir("ta_find");
  SynthOptions o;
  o.width = 64;
  o.height = 48;
  o.num_frames = 3;
  o.stereo = false;
  SynthWriteOptions w;
  WriteSynthDataset(SynthScene(o), dir.path + "/env/Easy/P000", w);
  WriteSynthDataset(SynthScene(o), dir.path + "/env/Easy/P001", w);
  const auto seqs = FindSequences(DatasetKind::kTartanAir, dir.path);
  ASSERT_EQ(seqs.size(), 2u);
  EXPECT_EQ(seqs[0].name, "env_Easy_P000");
  EXPECT_THROW(FindSequences(DatasetKind::kPointOdyssey, dir.path), IoError);
  EXPECT_THROW(ReadTartanAir(dir.path + "/nope"), IoError);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
