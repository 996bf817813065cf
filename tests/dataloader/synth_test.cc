// Generator: ground-truth flow = reprojection (static) / object motion (dynamic); determinism by seed.
#include <gtest/gtest.h>

#include <filesystem>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/synth.h"
#include "dataloader/synth_io.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

SynthOptions Small(uint64_t seed, int dynamic) {
  SynthOptions o;
  o.width = 96;
  o.height = 72;
  o.num_frames = 6;
  o.num_dynamic_objects = dynamic;
  o.seed = seed;
  return o;
}

TEST(SynthTest, FlowIsReprojectionOnStaticAndObjectMotionOnDynamicPixels) {
  for (auto scene : {SynthOptions::Scene::kRoom, SynthOptions::Scene::kStreet}) {
    SynthOptions o = Small(7, 3);
    o.scene = scene;
    const SynthScene sc(o);
    const Intrinsics K = sc.intrinsics();
    int64_t n_static = 0, n_dyn = 0, n_dyn_moving = 0;
    double max_static = 0, max_dyn = 0;
    for (int t = 0; t + 1 < o.num_frames; ++t) {
      const SynthFrame f = sc.Render(t);
      const Eigen::Isometry3d T_wc = sc.CameraPose(t).inverse(), T_c1w = sc.CameraPose(t + 1);
      for (int y = 0; y < o.height; ++y)
        for (int x = 0; x < o.width; ++x) {
          const double d = f.depth.at(y, x);
          Eigen::Vector3d Xw = T_wc * Eigen::Vector3d((x - K.cx) / K.fx * d, (y - K.cy) / K.fy * d, d);
          const int id = f.instance.at(y, x);
          const bool dyn = f.dynamic_mask.at(y, x) == 0;
          ASSERT_EQ(dyn, id > 0 && sc.ObjectIsDynamic(id - 1));
          auto project = [&](const Eigen::Vector3d& X) {
            const Eigen::Vector3d c = T_c1w * X;
            return Eigen::Vector2d(K.fx * c.x() / c.z() + K.cx - x, K.fy * c.y() / c.z() + K.cy - y);
          };
          const Eigen::Vector2d gt(f.flow.at(y, x, 0), f.flow.at(y, x, 1));
          if (!gt.allFinite()) continue;
          if (!dyn) {
            max_static = std::max(max_static, (project(Xw) - gt).norm());
            ++n_static;
          } else {
            const Eigen::Vector3d Xw1 = sc.ObjectPose(id - 1, t + 1) * sc.ObjectPose(id - 1, t).inverse() * Xw;
            max_dyn = std::max(max_dyn, (project(Xw1) - gt).norm());
            if ((project(Xw) - gt).norm() > 0.05) ++n_dyn_moving;  // the object really moves
            ++n_dyn;
          }
        }
    }
    std::printf("scene %d: static px %lld max err %.2e px; dynamic px %lld (moving %lld) max err %.2e px\n",
                int(scene), (long long)n_static, max_static, (long long)n_dyn, (long long)n_dyn_moving, max_dyn);
    EXPECT_GT(n_static, 1000);
    EXPECT_GT(n_dyn, 50);
    EXPECT_GT(n_dyn_moving, n_dyn / 2);
    EXPECT_LT(max_static, 2e-3);  // float32 storage of flow and depth
    EXPECT_LT(max_dyn, 2e-3);
  }
}

TEST(SynthTest, FlowWarpsNextFrameOntoThisOne) {
  const SynthScene sc(Small(3, 2));
  const SynthFrame a = sc.Render(2), b = sc.Render(3);
  double warp = 0, ident = 0;
  int64_t n = 0;
  for (int y = 0; y < a.left.height; ++y)
    for (int x = 0; x < a.left.width; ++x) {
      const double u = x + a.flow.at(y, x, 0), v = y + a.flow.at(y, x, 1);
      if (!(u >= 0 && v >= 0 && u <= a.left.width - 2 && v <= a.left.height - 2)) continue;
      warp += std::abs(testing::SampleGray(a.left, x, y) - testing::SampleGray(b.left, u, v));
      ident += std::abs(testing::SampleGray(a.left, x, y) - testing::SampleGray(b.left, x, y));
      ++n;
    }
  std::printf("flow warp error %.2f vs identity %.2f (grey levels, %lld px)\n", warp / n, ident / n, (long long)n);
  EXPECT_LT(warp / n, 0.5 * ident / n);
}

TEST(SynthTest, SameSeedSameBytes) {
  testing::ScratchDir dir("synth_det");
  for (auto layout : {DatasetKind::kTartanAir, DatasetKind::kPointOdyssey}) {
    SynthWriteOptions w;
    w.layout = layout;
    SynthOptions o = Small(11, layout == DatasetKind::kPointOdyssey ? 2 : 0);
    o.num_frames = 3;
    SynthOptions o2 = o;
    o2.threads = 2;  // thread count must not change the output
    WriteSynthDataset(SynthScene(o), dir.path + "/a", w);
    WriteSynthDataset(SynthScene(o2), dir.path + "/b", w);
    o.seed = 12;
    WriteSynthDataset(SynthScene(o), dir.path + "/c", w);
    int files = 0, differ_c = 0;
    for (const auto& e : std::filesystem::recursive_directory_iterator(dir.path + "/a")) {
      if (!e.is_regular_file()) continue;
      const auto rel = std::filesystem::relative(e.path(), dir.path + "/a").string();
      const auto a = ReadFileBytes(e.path().string());
      EXPECT_EQ(a, ReadFileBytes(dir.path + "/b/" + rel)) << rel;
      if (rel != "d3flow_synth.txt" && a != ReadFileBytes(dir.path + "/c/" + rel)) ++differ_c;
      ++files;
    }
    EXPECT_GT(files, 10);
    EXPECT_GT(differ_c, files / 2);  // another seed gives another scene
    RemoveAll(dir.path + "/a");
    RemoveAll(dir.path + "/b");
    RemoveAll(dir.path + "/c");
  }
}

TEST(SynthTest, OptionsAreValidated) {
  SynthOptions o;
  o.width = 4;
  try {
    o.Validate();
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("width"), std::string::npos);
  }
}

}  // namespace
}  // namespace data
}  // namespace d3flow
