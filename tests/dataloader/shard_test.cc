// Shards: write/read round trip with random access, gt/ only through OpenGroundTruth (counted), atomic writes,
// truncated and foreign files, unwritable outputs.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <thread>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/shard.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

namespace fs = std::filesystem;

ImageU8 Pattern(int w, int h, int c, int seed) {
  ImageU8 im(w, h, c);
  for (size_t i = 0; i < im.size(); ++i) im.data[i] = uint8_t((i * 7 + size_t(seed) * 31 + (i / 97) * 3) % 251);
  return im;
}

size_t CountEntries(const std::string& dir) {
  size_t n = 0;
  for (const auto& e : fs::directory_iterator(dir)) (void)e, ++n;
  return n;
}

// Two sequences: "a" stereo with ground truth (5 frames), "b" mono without (3 frames).
void WriteTestShard(const std::string& path) {
  ShardWriter w(path, "test");
  ShardSequenceMeta a;
  a.name = "a";
  a.num_frames = 5;
  a.width = 40;
  a.height = 30;
  a.stereo = true;
  a.baseline = 0.1;
  a.prior = "object";
  a.gt_poses = a.gt_depth = a.gt_dynamic_mask = a.gt_flow = true;
  ShardSequenceMeta b = a;
  b.name = "b";
  b.num_frames = 3;
  b.stereo = false;
  b.gt_poses = b.gt_depth = b.gt_dynamic_mask = b.gt_flow = false;
  const int ha = w.BeginSequence(a), hb = w.BeginSequence(b);
  std::thread tb([&] {
    for (int i = 0; i < 3; ++i) w.WriteFrame(hb, i, Pattern(40, 30, 3, 100 + i), nullptr, Pattern(40, 30, 1, 200 + i));
  });
  for (int i = 0; i < 5; ++i) {
    ImageF32 depth(40, 30, 1, float(i + 1)), flow(40, 30, 2, 0.5f);
    ImageU8 dyn(40, 30, 1, 1);
    const ImageU8 right = Pattern(40, 30, 3, 50 + i);
    ShardGtFrame g;
    g.depth = &depth;
    g.flow = &flow;
    g.dynamic_mask = &dyn;
    w.WriteFrame(ha, i, Pattern(40, 30, 3, i), &right, Pattern(40, 30, 1, 10 + i), g);
  }
  tb.join();
  ShardPairs p;
  p.pairs = {{0, 1}, {1, 3}};
  p.flow = {3.5f, 9.f};
  p.init_pose = {geo::Pose7{1, 0, 0, 0, 0, 0, 1}, geo::Pose7{0, 1, 0, 0, 0, 0, 1}};
  std::vector<Intrinsics> K(5, Intrinsics{30, 31, 20, 15});
  std::vector<geo::Pose7> poses(5, geo::Pose7{0, 0, 0, 0, 0, 0, 1});
  poses[3][0] = 2.5;
  w.EndSequence(ha, K, {0, .1, .2, .3, .4}, p, poses);
  w.EndSequence(hb, std::vector<Intrinsics>(3, Intrinsics{30, 31, 20, 15}), {0, 1, 2}, ShardPairs{});
  w.Commit();
}

TEST(ShardTest, RoundTripRandomAccessAndGroundTruthDoor) {
  testing::ScratchDir dir("shard_rt");
  const std::string path = dir.path + "/x.h5";
  WriteTestShard(path);
  EXPECT_EQ(CountEntries(dir.path), 1u);  // no temp file left
  const int64_t gt_before = ShardReader::GroundTruthAccessCount();
  int observed = 0;
  ShardReader::SetGroundTruthObserver([&](const std::string& f, const std::string& s) {
    EXPECT_EQ(f, path);
    EXPECT_TRUE(s == "a" || s == "b");
    ++observed;
  });
  ShardReader r(path);
  EXPECT_EQ(r.format_version(), kShardFormatVersionRaw);  // raw images: still version 1
  ASSERT_EQ(r.sequences().size(), 2u);
  const int a = r.FindSequence("a"), b = r.FindSequence("b");
  EXPECT_TRUE(r.sequences()[size_t(a)].has_right);
  EXPECT_TRUE(r.sequences()[size_t(a)].has_ground_truth);
  EXPECT_FALSE(r.sequences()[size_t(b)].has_ground_truth);
  EXPECT_EQ(r.sequences()[size_t(a)].pairs.pairs[1][1], 3);
  EXPECT_FLOAT_EQ(r.sequences()[size_t(a)].pairs.flow[1], 9.f);
  EXPECT_EQ(r.sequences()[size_t(a)].prior, "object");
  // Random access from two threads.
  auto check = [&](int seq, int i) {
    const ShardFrame f = r.ReadFrame(seq, i);
    const int base = seq == a ? 0 : 100;
    EXPECT_EQ(f.image.data, Pattern(40, 30, 3, base + i).data);
    EXPECT_EQ(f.prior_mask.data, Pattern(40, 30, 1, (seq == a ? 10 : 200) + i).data);
    if (seq == a) {
      EXPECT_EQ(f.image_right.data, Pattern(40, 30, 3, 50 + i).data);
    }
  };
  std::thread t([&] {
    for (int k = 0; k < 20; ++k) check(a, (k * 3) % 5);
  });
  for (int k = 0; k < 20; ++k) check(b, k % 3);
  t.join();
  const auto clip = r.ReadFrames(a, {4, 0, 2});
  EXPECT_EQ(clip[0].frame, 4);
  EXPECT_DOUBLE_EQ(clip[2].timestamp, 0.2);
  EXPECT_THROW(r.ReadFrame(a, 5), InvalidArgument);
  // Nothing above touched gt/.
  EXPECT_EQ(ShardReader::GroundTruthAccessCount(), gt_before);
  EXPECT_EQ(observed, 0);
  const ShardGroundTruth gt = r.OpenGroundTruth(a);
  EXPECT_EQ(ShardReader::GroundTruthAccessCount(), gt_before + 1);
  EXPECT_EQ(observed, 1);
  EXPECT_DOUBLE_EQ(gt.Poses()[3][0], 2.5);
  EXPECT_FLOAT_EQ(gt.Depth(2).at(5, 5), 3.f);
  EXPECT_FLOAT_EQ(gt.Flow(3).at(1, 1, 1), 0.5f);
  EXPECT_THROW(gt.Flow(4), InvalidArgument);
  EXPECT_FALSE(gt.has_object_mask());
  EXPECT_THROW(r.OpenGroundTruth(b), InvalidArgument);  // attempts are counted too
  EXPECT_EQ(ShardReader::GroundTruthAccessCount(), gt_before + 2);
  ShardReader::SetGroundTruthObserver(nullptr);
}

// gt/depth and gt/flow as float16 (ShardWriterOptions::gt_half): every value read back is a float16 number (10
// mantissa bits: v * 2^(10 - floor(log2 |v|)) is an integer) within half a float16 step of what was written; 0
// stays 0, signs stay, above 65504 becomes +inf; the float32 shard keeps the bits; the file is much smaller.
TEST(ShardTest, HalfGroundTruthIsTheFloat16RoundingAndHalfTheSize) {
  testing::ScratchDir dir("shard_half");
  const int W = 64, H = 48, N = 6;
  auto depth_at = [](int i, int x, int y) -> float {
    if (x == 0 && y == 0) return 0.f;                 // invalid depth
    if (x == 1 && y == 0) return 70000.f + float(i);  // beyond float16: +inf (no disparity)
    return 0.37f + 0.173f * float(x) + 0.0519f * float(y * y) + 11.3f * float(i) + 1e-3f * float((x * 31 + y) % 17);
  };
  auto flow_at = [](int i, int x, int y, int c) -> float {
    return (c ? -1.f : 1.f) * (0.01f * float(x * y % 97) + 3.7f * float(i)) + 0.123f * float(c);
  };
  std::vector<std::string> paths;
  for (bool half : {false, true}) {
    ShardWriterOptions o;
    o.gt_half = half;
    const std::string path = dir.path + (half ? "/half.h5" : "/f32.h5");
    paths.push_back(path);
    ShardWriter w(path, "test", o);
    ShardSequenceMeta m;
    m.name = "s";
    m.num_frames = N;
    m.width = W;
    m.height = H;
    m.prior = "object";
    m.gt_poses = m.gt_depth = m.gt_flow = true;
    const int h = w.BeginSequence(m);
    for (int i = 0; i < N; ++i) {
      ImageF32 depth(W, H, 1), flow(W, H, 2);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          depth.at(y, x) = depth_at(i, x, y);
          for (int c = 0; c < 2; ++c) flow.at(y, x, c) = flow_at(i, x, y, c);
        }
      ShardGtFrame g;
      g.depth = &depth;
      g.flow = &flow;
      w.WriteFrame(h, i, Pattern(W, H, 3, i), nullptr, Pattern(W, H, 1, 10 + i), g);
    }
    w.EndSequence(h, std::vector<Intrinsics>(N, Intrinsics{30, 31, 20, 15}), {0, .1, .2, .3, .4, .5}, ShardPairs{},
                  std::vector<geo::Pose7>(N, geo::Pose7{0, 0, 0, 0, 0, 0, 1}));
    w.Commit();
  }
  auto is_f16_near = [](float r, float v) {
    if (v == 0) return r == 0;
    if (std::fabs(v) > 65504.f) return std::isinf(r) && r > 0;
    if (std::signbit(r) != std::signbit(v) || !std::isfinite(r)) return false;
    const int e = int(std::floor(std::log2(std::fabs(double(r)))));
    const double m = std::ldexp(std::fabs(double(r)), 10 - std::max(e, -14));
    return m == std::floor(m) && std::fabs(double(r) - double(v)) <= std::ldexp(std::fabs(double(v)), -11) * 1.0001;
  };
  ShardReader f32(paths[0]), half(paths[1]);
  const ShardGroundTruth g32 = f32.OpenGroundTruth(0), g16 = half.OpenGroundTruth(0);
  int64_t checked = 0, inexact = 0;
  for (int i = 0; i < N; ++i) {
    const ImageF32 d32 = g32.Depth(i), d16 = g16.Depth(i);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        ASSERT_EQ(d32.at(y, x), depth_at(i, x, y));
        ASSERT_TRUE(is_f16_near(d16.at(y, x), depth_at(i, x, y)))
            << "depth frame " << i << " (" << x << "," << y << "): " << depth_at(i, x, y) << " -> " << d16.at(y, x);
        inexact += d16.at(y, x) != depth_at(i, x, y);
        ++checked;
      }
    if (i + 1 == N) continue;
    const ImageF32 f32f = g32.Flow(i), f16f = g16.Flow(i);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        for (int c = 0; c < 2; ++c) {
          ASSERT_EQ(f32f.at(y, x, c), flow_at(i, x, y, c));
          ASSERT_TRUE(is_f16_near(f16f.at(y, x, c), flow_at(i, x, y, c))) << "flow frame " << i;
        }
  }
  EXPECT_GT(inexact, checked / 2);  // the values were rounded, not stored as float32
  const auto s32 = fs::file_size(paths[0]), s16 = fs::file_size(paths[1]);
  std::cout << "float32 gt shard " << s32 << " bytes, float16 " << s16 << " bytes\n";
  EXPECT_LT(double(s16), 0.7 * double(s32));
}

TEST(ShardTest, AbortAndErrorsLeaveNoFile) {
  testing::ScratchDir dir("shard_abort");
  {
    ShardWriter w(dir.path + "/x.h5", "test");
    ShardSequenceMeta m;
    m.name = "s";
    m.num_frames = 2;
    m.width = 8;
    m.height = 8;
    m.prior = "object";
    const int h = w.BeginSequence(m);
    w.WriteFrame(h, 0, Pattern(8, 8, 3, 0), nullptr, Pattern(8, 8, 1, 0));
    EXPECT_TRUE(IsFile(w.temp_path()));
    EXPECT_THROW(w.WriteFrame(h, 1, Pattern(9, 8, 3, 0), nullptr, Pattern(8, 8, 1, 0)), InvalidArgument);
    EXPECT_THROW(w.EndSequence(h, {}, {}, {}), InvalidArgument);  // frame 1 missing
    EXPECT_THROW(w.Commit(), InvalidArgument);                   // sequence not ended
  }  // destroyed without a successful Commit
  EXPECT_EQ(CountEntries(dir.path), 0u);
  // Unwritable destinations.
  WriteTextFile(dir.path + "/file", "x");
  try {
    ShardWriter w(dir.path + "/file/x.h5", "test");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("file/x.h5"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ShardWriter(dir.path + "/missing_dir/x.h5", "test"), IoError);
  EXPECT_EQ(CountEntries(dir.path), 1u);
}

TEST(ShardTest, TruncatedAndForeignFiles) {
  testing::ScratchDir dir("shard_bad");
  const std::string path = dir.path + "/x.h5";
  WriteTestShard(path);
  const auto bytes = ReadFileBytes(path);
  for (size_t keep : {bytes.size() / 2, bytes.size() - 200, size_t(100)}) {
    const std::string t = dir.path + "/t.h5";
    WriteFileBytes(t, bytes.data(), keep);
    try {
      ShardReader r(t);
      // HDF5 may open a file whose tail is cut: then reading chunks must fail cleanly.
      for (size_t s = 0; s < r.sequences().size(); ++s)
        for (int i = 0; i < r.sequences()[s].num_frames; ++i) r.ReadFrame(int(s), i);
      ADD_FAILURE() << "truncated shard (" << keep << " bytes) read without error";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("t.h5"), std::string::npos) << e.what();
      std::printf("truncated to %zu bytes: %s\n", keep, e.what());
    }
  }
  WriteTextFile(dir.path + "/text.h5", "not hdf5");
  EXPECT_THROW(ShardReader(dir.path + "/text.h5"), IoError);
  EXPECT_THROW(ShardReader(dir.path + "/none.h5"), IoError);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
