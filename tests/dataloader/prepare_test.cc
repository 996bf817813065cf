// prepare end to end: synthetic dataset -> shard -> our reader and h5py agree; pair flows within [lo, hi];
// epipolar init rotations close to ground truth; saliency prior IoU with the object mask reported.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>

#include "common/error.h"
#include "dataloader/npy.h"
#include "dataloader/prepare.h"
#include "dataloader/priors.h"
#include "dataloader/shard.h"
#include "dataloader/synth_io.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

// Tolerances on synthetic pairs at 128x96 (fx = 64 px, so 1 deg ~ 1.1 px), window 4, two moving objects.
// The error is feature-noise limited and shrinks with resolution (320x240: median 0.13, max 0.8-1.0 deg).
constexpr double kMaxRotationErrorDeg = 3.0;
constexpr double kMedianRotationErrorDeg = 0.75;
constexpr double kMedianTranslationDirErrorDeg = 10.0;

void MakeDataset(const std::string& root, DatasetKind layout, int nseq, int dynamic) {
  for (int k = 0; k < nseq; ++k) {
    SynthOptions o;
    o.width = 160;
    o.height = 120;
    o.num_frames = 12;
    o.num_dynamic_objects = dynamic;
    o.seed = uint64_t(20 + k);
    o.motion_scale = 1.5;
    o.scene = k % 2 ? SynthOptions::Scene::kStreet : SynthOptions::Scene::kRoom;
    SynthWriteOptions w;
    w.layout = layout;
    w.png_rgb = false;
    WriteSynthDataset(SynthScene(o), root + "/scene" + std::to_string(k), w);
  }
}

PrepareOptions Opts(DatasetKind kind, const std::string& in, const std::string& out, const std::string& prior) {
  PrepareOptions p;
  p.kind = kind;
  p.input = in;
  p.output = out;
  p.prior = prior;
  p.width = 128;
  p.height = 96;
  p.pairs.window = 4;
  p.pairs.flow_lo = 2.0;
  p.pairs.flow_hi = 25.0;
  p.jobs = 2;
  p.progress = false;
  return p;
}

TEST(PrepareTest, PointOdysseyToShardMatchesReaderAndH5py) {
  testing::ScratchDir dir("prep_po");
  MakeDataset(dir.path + "/po", DatasetKind::kPointOdyssey, 2, 2);
  const PrepareOptions p = Opts(DatasetKind::kPointOdyssey, dir.path + "/po", dir.path + "/po.h5", "object");
  const PrepareStats st = RunPrepare(p);
  std::printf("prepare: %d seqs, %lld frames, %lld pairs, %.1f frames/s\n", st.sequences, (long long)st.frames,
              (long long)st.pairs, st.frames_per_second);
  EXPECT_EQ(st.sequences, 2);
  EXPECT_EQ(st.frames, 24);
  ShardReader r(p.output);
  ASSERT_EQ(r.sequences().size(), 2u);
  std::vector<double> rot_err, dir_err;
  std::filesystem::create_directories(dir.path + "/expected");
  for (int s = 0; s < 2; ++s) {
    const auto& info = r.sequences()[size_t(s)];
    EXPECT_EQ(info.width, 128);
    EXPECT_EQ(info.height, 96);
    EXPECT_TRUE(info.has_right);
    EXPECT_EQ(info.prior, "object");
    EXPECT_GT(info.pairs.pairs.size(), 5u) << info.name;
    for (size_t m = 0; m < info.pairs.pairs.size(); ++m) {
      const auto pr = info.pairs.pairs[m];
      EXPECT_LT(pr[0], pr[1]);
      EXPECT_LE(pr[1] - pr[0], p.pairs.window);
      EXPECT_GE(info.pairs.flow[m], p.pairs.flow_lo);
      EXPECT_LE(info.pairs.flow[m], p.pairs.flow_hi);
    }
    // Ground truth is opened explicitly here (evaluation-style use).
    const ShardGroundTruth gt = r.OpenGroundTruth(s);
    const auto poses = gt.Poses();
    for (size_t m = 0; m < info.pairs.pairs.size(); ++m) {
      const auto pr = info.pairs.pairs[m];
      const Eigen::Isometry3d T_ji = geo::PoseFromVec7(poses[size_t(pr[1])]) * geo::PoseFromVec7(poses[size_t(pr[0])]).inverse();
      const Eigen::Isometry3d E = geo::PoseFromVec7(info.pairs.init_pose[m]);
      rot_err.push_back(geo::RotationAngleDeg(E.rotation().transpose() * T_ji.rotation()));
      const double c = E.translation().normalized().dot(T_ji.translation().normalized());
      dir_err.push_back(std::acos(std::clamp(c, -1.0, 1.0)) * 180 / 3.14159265358979323846);
      EXPECT_NEAR(E.translation().norm(), 1.0, 1e-5);
    }
    // Expected contents from our reader, for h5py.
    const int N = info.num_frames;
    std::vector<int> all(static_cast<size_t>(N));
    for (int i = 0; i < N; ++i) all[size_t(i)] = i;
    std::vector<uint8_t> imgs, right, prior;
    for (const auto& f : r.ReadFrames(s, all)) {
      imgs.insert(imgs.end(), f.image.data.begin(), f.image.data.end());
      right.insert(right.end(), f.image_right.data.begin(), f.image_right.data.end());
      prior.insert(prior.end(), f.prior_mask.data.begin(), f.prior_mask.data.end());
    }
    std::vector<float> K, ip;
    for (const auto& k : info.intrinsics) K.insert(K.end(), {float(k.fx), float(k.fy), float(k.cx), float(k.cy)});
    for (const auto& q : info.pairs.init_pose) ip.insert(ip.end(), q.begin(), q.end());
    std::vector<int32_t> pairs;
    for (const auto& q : info.pairs.pairs) pairs.insert(pairs.end(), q.begin(), q.end());
    std::vector<float> depth;
    for (int i = 0; i < N; ++i) {
      const auto d = gt.Depth(i);
      depth.insert(depth.end(), d.data.begin(), d.data.end());
    }
    const int64_t M = int64_t(info.pairs.pairs.size()), H = 96, W = 128;
    WriteNpz(dir.path + "/expected/" + info.name + ".npz",
             {{"images", MakeNpy<uint8_t>({N, H, W, 3}, imgs.data())},
              {"images_right", MakeNpy<uint8_t>({N, H, W, 3}, right.data())},
              {"prior_mask", MakeNpy<uint8_t>({N, H, W}, prior.data())},
              {"intrinsics", MakeNpy<float>({N, 4}, K.data())},
              {"timestamps", MakeNpy<double>({N}, info.timestamps.data())},
              {"pairs", MakeNpy<int32_t>({M, 2}, pairs.data())},
              {"pair_flow", MakeNpy<float>({M}, info.pairs.flow.data())},
              {"init_pose", MakeNpy<float>({M, 7}, ip.data())},
              {"gt__poses", MakeNpy<double>({N, 7}, poses.data()->data())},
              {"gt__depth", MakeNpy<float>({N, H, W}, depth.data())}});
  }
  std::sort(rot_err.begin(), rot_err.end());
  std::sort(dir_err.begin(), dir_err.end());
  std::printf("epipolar init vs ground truth over %zu pairs: rotation error median %.3f max %.3f deg; "
              "translation direction median %.2f max %.2f deg\n",
              rot_err.size(), rot_err[rot_err.size() / 2], rot_err.back(), dir_err[dir_err.size() / 2], dir_err.back());
  EXPECT_LT(rot_err.back(), kMaxRotationErrorDeg);
  EXPECT_LT(rot_err[rot_err.size() / 2], kMedianRotationErrorDeg);
  EXPECT_LT(dir_err[dir_err.size() / 2], kMedianTranslationDirErrorDeg);
  const std::string py = D3FLOW_TEST_PYTHON;
  if (py.empty() || std::system((py + " -c 'import h5py' 2>/dev/null").c_str()) != 0) {
    std::printf("h5py not available: cross-check skipped\n");
  } else {
    EXPECT_EQ(std::system((py + " " D3FLOW_H5_CHECK_SCRIPT " " + p.output + " " + dir.path + "/expected").c_str()), 0);
  }
}

// --image-codec jpeg: the same pipeline writes shard format v2; frames decode within JPEG tolerance of the raw
// shard's, priors, pairs and intrinsics are identical; --no-gt leaves no gt/.
TEST(PrepareTest, JpegShardVersion2MatchesRawShard) {
  testing::ScratchDir dir("prep_v2");
  MakeDataset(dir.path + "/ta", DatasetKind::kTartanAir, 2, 0);
  PrepareOptions raw = Opts(DatasetKind::kTartanAir, dir.path + "/ta", dir.path + "/raw.h5", "object");
  PrepareOptions jp = raw;
  jp.output = dir.path + "/jpeg.h5";
  jp.image_codec = "jpeg";
  jp.jpeg_quality = 90;
  jp.write_ground_truth = false;
  RunPrepare(raw);
  RunPrepare(jp);
  ShardReader a(raw.output), b(jp.output);
  EXPECT_EQ(a.format_version(), 1);
  EXPECT_EQ(b.format_version(), 2);
  EXPECT_EQ(b.image_codec(), "jpeg");
  ASSERT_EQ(a.sequences().size(), b.sequences().size());
  double worst = 0;
  for (size_t s = 0; s < a.sequences().size(); ++s) {
    const auto &ia = a.sequences()[s], &ib = b.sequences()[s];
    EXPECT_TRUE(ia.has_ground_truth);
    EXPECT_FALSE(ib.has_ground_truth);
    EXPECT_EQ(ia.pairs.pairs, ib.pairs.pairs);  // pair selection runs on the decoded source, not the JPEG
    EXPECT_EQ(ia.pairs.flow, ib.pairs.flow);
    for (int i = 0; i < ia.num_frames; ++i) {
      const ShardFrame fa = a.ReadFrame(int(s), i), fb = b.ReadFrame(int(s), i);
      EXPECT_EQ(fa.prior_mask.data, fb.prior_mask.data);
      EXPECT_EQ(fa.intrinsics.fx, fb.intrinsics.fx);
      double e = 0;
      for (size_t k = 0; k < fa.image.size(); ++k) e += std::abs(int(fa.image.data[k]) - int(fb.image.data[k]));
      worst = std::max(worst, e / double(fa.image.size()));
    }
    std::printf("%s: raw images %lld bytes, JPEG %lld bytes\n", ia.name.c_str(), (long long)ia.image_bytes,
                (long long)ib.image_bytes);
    EXPECT_LT(ib.image_bytes * 3, ia.image_bytes);
  }
  std::printf("prepare v2 q90: worst per-frame mean abs error vs raw %.2f levels; files %lld vs %lld bytes\n", worst,
              (long long)std::filesystem::file_size(raw.output), (long long)std::filesystem::file_size(jp.output));
  // 128x96 area-downsampled generator textures are dense (shard_v2_test bounds q90 at 3.25 on 128x96 renders).
  EXPECT_LT(worst, 4.0);
  EXPECT_GT(worst, 0.0);
  PrepareOptions bad = jp;
  bad.image_codec = "webp";
  EXPECT_THROW(bad.Validate(), InvalidArgument);
  bad.image_codec = "jpeg";
  bad.jpeg_quality = 0;
  EXPECT_THROW(bad.Validate(), InvalidArgument);
}

TEST(PrepareTest, TartanAirSaliencyPriorIoU) {
  testing::ScratchDir dir("prep_ta");
  MakeDataset(dir.path + "/ta", DatasetKind::kTartanAir, 1, 0);
  PrepareOptions p = Opts(DatasetKind::kTartanAir, dir.path + "/ta", dir.path + "/ta.h5", "saliency");
  const PrepareStats st = RunPrepare(p);
  EXPECT_GT(st.pairs, 3);
  ShardReader r(p.output);
  ASSERT_EQ(r.sequences().size(), 1u);
  EXPECT_EQ(r.sequences()[0].prior, "saliency");
  const ShardGroundTruth gt = r.OpenGroundTruth(0);
  ASSERT_TRUE(gt.has_object_mask());
  double iou = 0, fg = 0;
  const int N = r.sequences()[0].num_frames;
  for (int i = 0; i < N; ++i) {
    const ImageU8 sal = r.ReadFrame(0, i).prior_mask;
    ImageU8 obj = gt.ObjectMask(i);
    for (auto& v : obj.data) v = v == 0 ? 1 : 0;  // instance ids -> prior convention
    iou += ForegroundIoU(sal, obj);
    for (auto v : sal.data) fg += v == 0;
  }
  std::printf("saliency prior: mean IoU with the object mask %.3f over %d frames (foreground %.1f%% of pixels)\n",
              iou / N, N, 100.0 * fg / (double(N) * 128 * 96));
  EXPECT_GE(iou / N, 0.0);
  EXPECT_LE(iou / N, 1.0);
}

TEST(PrepareTest, OptionsAndPriorSeam) {
  PrepareOptions p = Opts(DatasetKind::kTartanAir, "/x", "/y.h5", "dino");
  try {
    p.Validate();
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("dino"), std::string::npos);
  }
  // The seam: a registered provider makes --prior dino valid.
  struct Fake : PriorMaskProvider {
    std::string kind() const override { return "dino"; }
    ImageU8 Compute(const PriorInput& in) override { return ImageU8(in.rgb->width, in.rgb->height, 1, 1); }
  };
  RegisterPriorProvider("dino", [] { return std::make_unique<Fake>(); });
  EXPECT_NO_THROW(p.Validate());
  p.pairs.flow_hi = 1.0;
  EXPECT_THROW(p.Validate(), InvalidArgument);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
