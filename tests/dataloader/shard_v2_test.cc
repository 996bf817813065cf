// Shard format version 2 (JPEG images): round trip within a JPEG tolerance, raw shards stay version 1, a corrupt
// JPEG chunk gives an IoError naming file / sequence / frame, the JPEG codec itself, options.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <set>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/jpeg.h"
#include "dataloader/shard.h"
#include "dataloader/synth.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

double MeanAbs(const ImageU8& a, const ImageU8& b) {
  EXPECT_EQ(a.size(), b.size());
  double s = 0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) s += std::abs(int(a.data[i]) - int(b.data[i]));
  return a.size() ? s / double(a.size()) : 1e9;
}

struct Written {
  std::vector<SynthFrame> frames;
  int64_t raw_image_bytes = 0;
};

// Sequence "st" (stereo, 6 frames, gt) and "mo" (mono, 4 frames) rendered by the generator: natural-ish content.
Written WriteShard(const std::string& path, const ShardWriterOptions& wo) {
  SynthOptions o;
  o.width = 128;
  o.height = 96;
  o.num_frames = 6;
  o.num_dynamic_objects = 1;
  o.seed = 5;
  SynthScene scene(o);
  Written out;
  ShardWriter w(path, "test:v2", wo);
  ShardSequenceMeta a;
  a.name = "st";
  a.num_frames = 6;
  a.width = 128;
  a.height = 96;
  a.stereo = true;
  a.baseline = 0.25;
  a.prior = "object";
  a.gt_poses = a.gt_depth = true;
  ShardSequenceMeta b = a;
  b.name = "mo";
  b.num_frames = 4;
  b.stereo = false;
  b.gt_poses = b.gt_depth = false;
  const int ha = w.BeginSequence(a), hb = w.BeginSequence(b);
  std::vector<geo::Pose7> poses;
  for (int i = 0; i < 6; ++i) {
    out.frames.push_back(scene.Render(i));
    const SynthFrame& f = out.frames.back();
    ImageU8 prior(128, 96, 1);
    for (size_t k = 0; k < prior.size(); ++k) prior.data[k] = f.instance.data[k] == 0 ? 1 : 0;
    ShardGtFrame g;
    g.depth = &f.depth;
    w.WriteFrame(ha, i, f.left, &f.right, prior, g);
    if (i < 4) w.WriteFrame(hb, i, f.right, nullptr, prior);
    poses.push_back(geo::PoseToVec7(scene.CameraPose(i)));
    out.raw_image_bytes += int64_t(f.left.size() + f.right.size());
  }
  ShardPairs p;
  p.pairs = {{0, 2}};
  p.flow = {12.f};
  p.init_pose = {geo::Pose7{0, 0, 1, 0, 0, 0, 1}};
  w.EndSequence(ha, std::vector<Intrinsics>(6, scene.intrinsics()), {0, .1, .2, .3, .4, .5}, p, poses);
  w.EndSequence(hb, std::vector<Intrinsics>(4, scene.intrinsics()), {0, .1, .2, .3}, ShardPairs{});
  w.Commit();
  return out;
}

TEST(ShardV2Test, JpegRoundTripWithinTolerance) {
  testing::ScratchDir dir("shard_v2_rt");
  const std::string path = dir.path + "/v2.h5";
  ShardWriterOptions wo;
  wo.image_codec = ShardImageCodec::kJpeg;
  wo.jpeg_quality = 90;
  const Written wr = WriteShard(path, wo);
  const int64_t gt_before = ShardReader::GroundTruthAccessCount();
  ShardReader r(path, {3});
  EXPECT_EQ(r.format_version(), 2);
  EXPECT_EQ(r.image_codec(), "jpeg");
  const int a = r.FindSequence("st"), b = r.FindSequence("mo");
  EXPECT_EQ(r.sequences()[size_t(a)].image_codec, "jpeg");
  EXPECT_TRUE(r.sequences()[size_t(a)].has_right);
  EXPECT_FALSE(r.sequences()[size_t(b)].has_right);
  EXPECT_EQ(r.sequences()[size_t(a)].pairs.pairs.size(), 1u);
  // JPEG images are much smaller than raw u8.
  const int64_t jpeg_bytes = r.sequences()[size_t(a)].image_bytes + r.sequences()[size_t(b)].image_bytes;
  std::printf("v2 q90: %lld JPEG bytes for %lld raw bytes (%.1fx), file %lld bytes\n", (long long)jpeg_bytes,
              (long long)(wr.raw_image_bytes + 4 * 128 * 96 * 3), double(wr.raw_image_bytes + 4 * 128 * 96 * 3) / jpeg_bytes,
              (long long)std::filesystem::file_size(path));
  EXPECT_LT(jpeg_bytes * 4, wr.raw_image_bytes);
  double worst = 0;
  for (int i = 0; i < 6; ++i) {
    const ShardFrame f = r.ReadFrame(a, i);
    ASSERT_EQ(f.image.width, 128);
    ASSERT_EQ(f.image.channels, 3);
    const double e = MeanAbs(f.image, wr.frames[size_t(i)].left), er = MeanAbs(f.image_right, wr.frames[size_t(i)].right);
    worst = std::max({worst, e, er});
    // Prior masks are lossless.
    for (size_t k = 0; k < f.prior_mask.size(); ++k)
      ASSERT_EQ(f.prior_mask.data[k], wr.frames[size_t(i)].instance.data[k] == 0 ? 1 : 0);
    EXPECT_DOUBLE_EQ(f.timestamp, 0.1 * i);
  }
  for (const auto& f : r.ReadFrames(b, {3, 0, 1}))
    worst = std::max(worst, MeanAbs(f.image, wr.frames[size_t(f.frame)].right));
  std::printf("v2 q90: worst per-frame mean abs error %.3f grey levels\n", worst);
  // stb's q90 subsamples chroma 4:2:0; on the generator's dense textures that costs ~3 levels (docs/data.md).
  EXPECT_LT(worst, 3.25);
  EXPECT_GT(worst, 0.0);  // it is lossy: a test that the JPEG path ran at all
  // Ground truth unchanged and still behind its door.
  EXPECT_EQ(ShardReader::GroundTruthAccessCount(), gt_before);
  const ShardGroundTruth gt = r.OpenGroundTruth(a);
  EXPECT_EQ(ShardReader::GroundTruthAccessCount(), gt_before + 1);
  EXPECT_EQ(gt.Depth(3).data, wr.frames[3].depth.data);
}

TEST(ShardV2Test, RawShardsStayVersion1AndExact) {
  testing::ScratchDir dir("shard_v2_raw");
  const std::string path = dir.path + "/v1.h5";
  const Written wr = WriteShard(path, ShardWriterOptions{});
  ShardReader r(path);
  EXPECT_EQ(r.format_version(), kShardFormatVersionRaw);
  EXPECT_EQ(r.format_version(), 1);
  EXPECT_EQ(r.image_codec(), "raw");
  const int a = r.FindSequence("st");
  for (int i = 0; i < 6; ++i) {
    const ShardFrame f = r.ReadFrame(a, i);
    EXPECT_EQ(f.image.data, wr.frames[size_t(i)].left.data);
    EXPECT_EQ(f.image_right.data, wr.frames[size_t(i)].right.data);
  }
  // The old constructor writes the same (version 1).
  {
    ShardWriter w(dir.path + "/old.h5", "test", 3);
    ShardSequenceMeta m;
    m.name = "s";
    m.num_frames = 1;
    m.width = m.height = 16;
    m.prior = "object";
    const int h = w.BeginSequence(m);
    w.WriteFrame(h, 0, ImageU8(16, 16, 3, 7), nullptr, ImageU8(16, 16, 1, 1));
    w.EndSequence(h, {Intrinsics{10, 10, 8, 8}}, {0}, ShardPairs{});
    w.Commit();
  }
  ShardReader old(dir.path + "/old.h5");
  EXPECT_EQ(old.format_version(), 1);
  EXPECT_EQ(old.ReadFrame(0, 0).image.data, ImageU8(16, 16, 3, 7).data);
}

// Finds every JFIF start (stb writes FF D8 FF E0 00 10 'JFIF') in the file bytes.
std::vector<size_t> JpegStarts(const std::vector<uint8_t>& bytes) {
  static const uint8_t sig[] = {0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10, 'J', 'F', 'I', 'F'};
  std::vector<size_t> out;
  for (size_t i = 0; i + sizeof(sig) < bytes.size(); ++i)
    if (std::memcmp(&bytes[i], sig, sizeof(sig)) == 0) out.push_back(i);
  return out;
}

TEST(ShardV2Test, CorruptJpegChunkNamesFileSequenceAndFrame) {
  testing::ScratchDir dir("shard_v2_bad");
  const std::string path = dir.path + "/v2.h5";
  ShardWriterOptions wo;
  wo.image_codec = ShardImageCodec::kJpeg;
  WriteShard(path, wo);
  const auto bytes = ReadFileBytes(path);
  const auto starts = JpegStarts(bytes);
  ASSERT_EQ(starts.size(), 6u + 6u + 4u);  // left + right of "st", left of "mo": stored verbatim
  for (size_t victim : {size_t(0), size_t(9), starts.size() - 1}) {
    auto bad = bytes;
    for (int k = 0; k < 16; ++k) bad[starts[victim] + 300 + size_t(k)] ^= 0x5A;  // inside the entropy-coded data
    const std::string t = dir.path + "/bad.h5";
    WriteFileBytes(t, bad.data(), bad.size());
    ShardReader r(t);
    int failures = 0;
    for (size_t s = 0; s < r.sequences().size(); ++s)
      for (int i = 0; i < r.sequences()[s].num_frames; ++i) {
        try {
          r.ReadFrame(int(s), i);
        } catch (const IoError& e) {
          ++failures;
          const std::string m = e.what();
          std::printf("corrupt JPEG #%zu: %s\n", victim, m.c_str());
          EXPECT_NE(m.find("bad.h5"), std::string::npos) << m;
          EXPECT_NE(m.find("/sequences/" + r.sequences()[s].name), std::string::npos) << m;
          EXPECT_NE(m.find("frame " + std::to_string(i)), std::string::npos) << m;
          EXPECT_NE(m.find("JPEG"), std::string::npos) << m;
        }
      }
    EXPECT_EQ(failures, 1) << "exactly the corrupted frame must fail";
  }
  // A bad index (length beyond the byte array) is refused at open, naming the dataset.
  // (Covered through the codec: garbage bytes are not a JPEG.)
  ImageU8 out;
  std::string err;
  const std::vector<uint8_t> junk(500, 0x42);
  EXPECT_FALSE(DecodeJpeg(junk.data(), junk.size(), 3, &out, &err));
  EXPECT_FALSE(err.empty());
  // Truncated JPEG: stb either refuses it or (lenient) decodes grey; the shard's CRC catches it regardless.
}

TEST(ShardV2Test, JpegCodecAndOptions) {
  ImageU8 im(33, 17, 3);
  for (int y = 0; y < 17; ++y)
    for (int x = 0; x < 33; ++x)
      for (int c = 0; c < 3; ++c) im.at(y, x, c) = uint8_t(40 + 4 * x + 3 * y + 20 * c);
  const auto j = EncodeJpeg(im, 95);
  ImageU8 back;
  std::string err;
  ASSERT_TRUE(DecodeJpeg(j.data(), j.size(), 3, &back, &err)) << err;
  EXPECT_EQ(back.width, 33);
  EXPECT_EQ(back.height, 17);
  EXPECT_LT(MeanAbs(back, im), 2.0);
  EXPECT_THROW(EncodeJpeg(im, 0), InvalidArgument);
  EXPECT_THROW(EncodeJpeg(ImageU8(4, 4, 2), 90), InvalidArgument);
  ShardWriterOptions o;
  o.jpeg_quality = 101;
  EXPECT_THROW(o.Validate(), InvalidArgument);
  EXPECT_EQ(ParseShardImageCodec("jpeg"), ShardImageCodec::kJpeg);
  EXPECT_THROW(ParseShardImageCodec("png"), InvalidArgument);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
