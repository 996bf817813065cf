// Generator: ground-truth flow = reprojection (static) / object motion (dynamic); determinism by seed.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <set>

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

uint64_t Fnv(uint64_t h, const void* data, size_t n) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 0x100000001b3ull;
  return h;
}
template <typename T>
uint64_t FnvImage(uint64_t h, const Image<T>& im) {
  return Fnv(h, im.data.data(), im.data.size() * sizeof(T));
}
uint64_t HashScene(const SynthOptions& o) {
  const SynthScene sc(o);
  uint64_t h = 0xcbf29ce484222325ull;
  for (int t = 0; t < o.num_frames; ++t) {
    const SynthFrame f = sc.Render(t);
    h = FnvImage(h, f.left);
    h = FnvImage(h, f.right);
    h = FnvImage(h, f.depth);
    h = FnvImage(h, f.instance);
    h = FnvImage(h, f.dynamic_mask);
    h = FnvImage(h, f.flow);
    const geo::Pose7 p = geo::PoseToVec7(sc.CameraPose(t));
    h = Fnv(h, p.data(), sizeof(double) * 7);
  }
  const Intrinsics K = sc.intrinsics();
  return Fnv(h, &K, sizeof(K));
}

// Default options must keep the generator's output of before the diversity options (hashes recorded with the
// generator of commit c540988): existing tests, benchmarks and held-out seeds depend on these bytes.
TEST(SynthTest, DefaultOptionsKeepTheirBytes) {
  SynthOptions a = Small(7, 3);
  a.num_frames = 3;
  SynthOptions b = Small(901, 0);
  b.num_frames = 3;
  b.scene = SynthOptions::Scene::kStreet;
  b.stereo = false;
  const uint64_t ha = HashScene(a), hb = HashScene(b);
  std::printf("default-option hashes: room %016llx street %016llx\n", (unsigned long long)ha, (unsigned long long)hb);
  EXPECT_EQ(ha, 0x386a3a3379a1880bull);
  EXPECT_EQ(hb, 0xc50ea7b1b3d188f1ull);
}

// Max flow error (px) of GT flow vs the reprojection of GT depth + poses (+ object motion) over frames 0..n-2;
// counts static / dynamic pixels.
struct GtCheck {
  double max_static = 0, max_dyn = 0;
  int64_t n_static = 0, n_dyn = 0;
};
GtCheck CheckGroundTruth(const SynthScene& sc, int frames) {
  GtCheck r;
  const Intrinsics K = sc.intrinsics();
  const auto& o = sc.options();
  for (int t = 0; t + 1 < frames; ++t) {
    const SynthFrame f = sc.Render(t);
    const Eigen::Isometry3d T_wc = sc.CameraPose(t).inverse(), T_c1w = sc.CameraPose(t + 1);
    for (int y = 0; y < o.height; ++y)
      for (int x = 0; x < o.width; ++x) {
        const double d = f.depth.at(y, x);
        const Eigen::Vector3d Xw = T_wc * Eigen::Vector3d((x - K.cx) / K.fx * d, (y - K.cy) / K.fy * d, d);
        const int id = f.instance.at(y, x);
        const bool dyn = f.dynamic_mask.at(y, x) == 0;
        EXPECT_EQ(dyn, id > 0 && sc.ObjectIsDynamic(id - 1));
        auto project = [&](const Eigen::Vector3d& X) {
          const Eigen::Vector3d c = T_c1w * X;
          return Eigen::Vector2d(K.fx * c.x() / c.z() + K.cx - x, K.fy * c.y() / c.z() + K.cy - y);
        };
        const Eigen::Vector2d gt(f.flow.at(y, x, 0), f.flow.at(y, x, 1));
        if (!gt.allFinite()) continue;
        if (!dyn) {
          r.max_static = std::max(r.max_static, (project(Xw) - gt).norm());
          ++r.n_static;
        } else {
          const Eigen::Vector3d Xw1 = sc.ObjectPose(id - 1, t + 1) * sc.ObjectPose(id - 1, t).inverse() * Xw;
          r.max_dyn = std::max(r.max_dyn, (project(Xw1) - gt).norm());
          ++r.n_dyn;
        }
      }
  }
  return r;
}

TEST(SynthTest, DiversityOptionsKeepGroundTruthExact) {
  using M = SynthOptions::Motion;
  struct Case {
    const char* what;
    SynthOptions o;
  };
  std::vector<Case> cases;
  auto base = [](uint64_t seed) {
    SynthOptions o = Small(seed, 2);
    o.num_frames = 4;
    o.stereo = false;
    return o;
  };
  for (M m : {M::kForward, M::kHandheld, M::kRotation}) {
    for (auto scene : {SynthOptions::Scene::kRoom, SynthOptions::Scene::kStreet, SynthOptions::Scene::kOutdoor}) {
      SynthOptions o = base(20 + int(m) * 3 + int(scene));
      o.motion = m;
      o.scene = scene;
      cases.push_back({"motion x scene", o});
    }
  }
  SynthOptions f = base(31);
  f.focal_scale = 1.5;
  cases.push_back({"focal 1.5", f});
  SynthOptions b = base(32);
  b.blur_samples = 3;
  b.shutter = 0.8;
  b.exposure_amp = 0.3;
  b.exposure_drift = 0.8;
  b.moving_light = true;
  b.texture_variety = true;
  b.num_dynamic_objects = 6;
  b.mover_size_lo = 0.5;
  b.mover_size_hi = 2.0;
  b.mover_speed_lo = 0.5;
  b.mover_speed_hi = 3.0;
  cases.push_back({"blur+light+textures+6 movers", b});
  for (uint64_t seed : {41ull, 42ull, 43ull}) cases.push_back({"preset diverse", RandomizeSynthOptions(base(seed), seed)});
  for (const auto& c : cases) {
    const SynthScene sc(c.o);
    const GtCheck r = CheckGroundTruth(sc, c.o.num_frames);
    std::printf("%-30s scene=%-7s motion=%-8s movers=%d: static px %lld max err %.1e, dynamic px %lld max err %.1e\n",
                c.what, SynthSceneName(c.o.scene).c_str(), SynthMotionName(c.o.motion).c_str(),
                c.o.num_dynamic_objects, (long long)r.n_static, r.max_static, (long long)r.n_dyn, r.max_dyn);
    EXPECT_GT(r.n_static, 1000) << c.what;
    EXPECT_LT(r.max_static, 2e-3) << c.what;
    EXPECT_LT(r.max_dyn, 2e-3) << c.what;
  }
  // Focal scale scales fx, fy only.
  const SynthScene s1(base(31)), s2(f);
  EXPECT_DOUBLE_EQ(s2.intrinsics().fx, 1.5 * s1.intrinsics().fx);
  EXPECT_DOUBLE_EQ(s2.intrinsics().fy, 1.5 * s1.intrinsics().fy);
  EXPECT_DOUBLE_EQ(s2.intrinsics().cx, s1.intrinsics().cx);
}

TEST(SynthTest, BlurAndLightingChangeImagesNotGroundTruth) {
  SynthOptions plain = Small(51, 3);
  plain.num_frames = 4;
  SynthOptions fancy = plain;
  fancy.blur_samples = 5;
  fancy.shutter = 0.9;
  fancy.exposure_amp = 0.3;
  fancy.exposure_drift = 1.0;
  fancy.moving_light = true;
  const SynthScene a(plain), b(fancy);
  double diff = 0, sharp_grad = 0, blur_grad = 0;
  for (int t = 0; t < 4; ++t) {
    const SynthFrame fa = a.Render(t), fb = b.Render(t);
    EXPECT_EQ(fa.depth.data, fb.depth.data);
    EXPECT_EQ(fa.instance.data, fb.instance.data);
    EXPECT_EQ(fa.dynamic_mask.data, fb.dynamic_mask.data);
    EXPECT_EQ(0, std::memcmp(fa.flow.data.data(), fb.flow.data.data(), fa.flow.data.size() * sizeof(float)));
    EXPECT_TRUE(a.CameraPose(t).isApprox(b.CameraPose(t), 0));
    for (size_t i = 0; i < fa.left.size(); ++i) diff += std::abs(int(fa.left.data[i]) - int(fb.left.data[i]));
    for (int y = 0; y < 72; ++y)
      for (int x = 1; x < 96; ++x) {
        sharp_grad += std::abs(int(fa.left.at(y, x, 1)) - int(fa.left.at(y, x - 1, 1)));
        blur_grad += std::abs(int(fb.left.at(y, x, 1)) - int(fb.left.at(y, x - 1, 1)));
      }
  }
  diff /= 4.0 * 96 * 72 * 3;
  std::printf("blur+lighting: mean |image difference| %.1f levels; gradient energy sharp %.0f vs blurred %.0f\n", diff,
              sharp_grad, blur_grad);
  EXPECT_GT(diff, 3.0);
  // Lighting alone: a gain, so gradients scale; blur must lower gradients relative to the lit sharp image.
  SynthOptions lit = fancy;
  lit.blur_samples = 1;
  const SynthScene c(lit);
  double lit_grad = 0;
  for (int t = 0; t < 4; ++t) {
    const SynthFrame fc = c.Render(t);
    for (int y = 0; y < 72; ++y)
      for (int x = 1; x < 96; ++x) lit_grad += std::abs(int(fc.left.at(y, x, 1)) - int(fc.left.at(y, x - 1, 1)));
  }
  std::printf("gradient energy lit sharp %.0f vs lit blurred %.0f\n", lit_grad, blur_grad);
  EXPECT_LT(blur_grad, 0.9 * lit_grad);
}

TEST(SynthTest, DiversePresetIsDeterministicAndCoversTheOptions) {
  SynthOptions base = Small(0, 0);
  std::set<int> scenes, motions;
  int with_movers = 0, blurred = 0, lit = 0, focal_varied = 0;
  const int n = 60;
  for (int k = 0; k < n; ++k) {
    const SynthOptions o = RandomizeSynthOptions(base, 1000 + uint64_t(k)), o2 = RandomizeSynthOptions(base, 1000 + uint64_t(k));
    EXPECT_EQ(o.seed, 1000u + uint64_t(k));
    EXPECT_EQ(int(o.scene), int(o2.scene));
    EXPECT_EQ(int(o.motion), int(o2.motion));
    EXPECT_EQ(o.focal_scale, o2.focal_scale);
    EXPECT_EQ(o.num_dynamic_objects, o2.num_dynamic_objects);
    EXPECT_LE(o.num_dynamic_objects, 6);
    EXPECT_EQ(o.width, base.width);
    scenes.insert(int(o.scene));
    motions.insert(int(o.motion));
    with_movers += o.num_dynamic_objects > 0;
    blurred += o.blur_samples > 1;
    lit += o.exposure_amp > 0 || o.exposure_drift != 0 || o.moving_light;
    focal_varied += std::abs(o.focal_scale - 1) > 0.05;
  }
  std::printf("diverse preset over %d seeds: %d with movers, %d blurred, %d with lighting change, %d focal != 1\n", n,
              with_movers, blurred, lit, focal_varied);
  EXPECT_EQ(scenes.size(), 3u);
  EXPECT_EQ(motions.size(), 4u);
  EXPECT_GT(with_movers, n / 4);
  EXPECT_LT(with_movers, 3 * n / 4);
  EXPECT_GT(blurred, n / 10);
  EXPECT_GT(lit, n / 4);
  EXPECT_GT(focal_varied, n / 2);
  // Same seed, same bytes through the generator too.
  const SynthOptions o = RandomizeSynthOptions(Small(0, 0), 77);
  SynthOptions o2 = o;
  o2.threads = 2;
  EXPECT_EQ(HashScene(o), HashScene(o2));
}

// --preset driving: forward drives in streets/outdoors whose per-frame camera motion, measured on the generator's
// own ground-truth poses, spans KITTI's ~1.2 m per frame (10 Hz), with little rotation -- the range the diverse
// preset reaches only in a few sequences.
TEST(SynthTest, DrivingPresetDrivesFastStraightAhead) {
  SynthOptions base = Small(0, 0);
  base.num_frames = 20;
  double lo = 1e9, hi = 0, max_rot = 0;
  int outdoor = 0, with_movers = 0;
  const int n = 24;
  for (int k = 0; k < n; ++k) {
    const SynthOptions o = RandomizeDrivingOptions(base, 2000 + uint64_t(k));
    const SynthOptions d = RandomizeSynthOptions(base, 2000 + uint64_t(k));
    EXPECT_EQ(o.num_dynamic_objects, d.num_dynamic_objects);  // the diverse draws stay (movers, blur, lighting)
    EXPECT_EQ(o.blur_samples, d.blur_samples);
    EXPECT_EQ(int(o.motion), int(SynthOptions::Motion::kForward));
    ASSERT_NE(int(o.scene), int(SynthOptions::Scene::kRoom));
    outdoor += o.scene == SynthOptions::Scene::kOutdoor;
    with_movers += o.num_dynamic_objects > 0;
    const SynthScene sc(o);
    for (int t = 0; t + 1 < o.num_frames; ++t) {
      const Eigen::Isometry3d rel = sc.CameraPose(t + 1) * sc.CameraPose(t).inverse();  // T_c(t+1) c(t)
      const double step = rel.translation().norm();
      lo = std::min(lo, step);
      hi = std::max(hi, step);
      // forward = camera +z: the motion of the camera centre, seen in frame t, points along +z
      const Eigen::Vector3d c_move = -(rel.rotation().transpose() * rel.translation());
      EXPECT_GT(c_move.z(), 0.9 * c_move.norm()) << "seed " << o.seed << " frame " << t;
      max_rot = std::max(max_rot, Eigen::AngleAxisd(rel.rotation()).angle() * 180 / 3.14159265358979);
    }
  }
  std::printf("driving preset over %d seeds: %.2f-%.2f m per frame, rotation <= %.2f deg per frame, %d outdoor, %d "
              "with movers\n", n, lo, hi, max_rot, outdoor, with_movers);
  EXPECT_GT(lo, 0.25);
  EXPECT_LT(lo, 0.6);
  EXPECT_GT(hi, 1.2);
  EXPECT_LT(hi, 2.0);
  EXPECT_LT(max_rot, 3.0);
  EXPECT_GT(outdoor, 0);
  EXPECT_LT(outdoor, n);
  EXPECT_GT(with_movers, 0);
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
