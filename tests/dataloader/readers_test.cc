// Readers: warping frame i into j with ground-truth depth and pose beats the identity warp by far (axes, pose
// direction, intrinsics); layout errors name the file.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/image_io.h"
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
  st.gt_poses[1] = geo::PoseToVec7([&] {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.translation() = Eigen::Vector3d(-s.baseline, 0, 0);
    return T * geo::PoseFromVec7(s.gt_poses[0]);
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

// Image folders (DAVIS-like): sorted *.jpg / *.png, guessed intrinsics; the focal scale of our generator reaches
// the TartanAir reader through d3flow_synth.txt.
TEST(ReadersTest, ImageFolderAndSynthIntrinsics) {
  testing::ScratchDir dir("imgdir");
  SynthOptions o;
  o.width = 64;
  o.height = 48;
  o.num_frames = 3;
  o.stereo = false;
  o.focal_scale = 1.3;
  SynthWriteOptions w;
  WriteSynthDataset(SynthScene(o), dir.path + "/ta", w);
  const Sequence ta = ReadTartanAir(dir.path + "/ta");
  EXPECT_DOUBLE_EQ(ta.intrinsics[0].fx, SynthScene(o).intrinsics().fx);
  EXPECT_DOUBLE_EQ(ta.intrinsics[0].fx, 320.0 * 64 / 640 * 1.3);
  // Two "videos": the PNG frames of the TartanAir folder copied as 00000.png.. and as .jpg.
  namespace fs = std::filesystem;
  fs::create_directories(dir.path + "/videos/a");
  fs::create_directories(dir.path + "/videos/b");
  for (int i = 0; i < 3; ++i) {
    char src[64], dst[64];
    std::snprintf(src, sizeof(src), "/ta/image_left/%06d_left.png", i);
    std::snprintf(dst, sizeof(dst), "/videos/a/%05d.png", 2 - i);  // names sort in reverse frame order
    fs::copy_file(dir.path + src, dir.path + dst);
  }
  fs::copy_file(dir.path + "/ta/image_left/000000_left.png", dir.path + "/videos/b/x1.png");
  fs::copy_file(dir.path + "/ta/image_left/000001_left.png", dir.path + "/videos/b/x2.PNG");
  WriteTextFile(dir.path + "/videos/b/notes.txt", "not an image");
  const auto seqs = FindSequences(DatasetKind::kImageFolder, dir.path + "/videos");
  ASSERT_EQ(seqs.size(), 2u);
  EXPECT_EQ(seqs[0].name, "a");
  const Sequence a = ReadSequence(DatasetKind::kImageFolder, seqs[0].path, seqs[0].name);
  EXPECT_EQ(a.num_frames, 3);
  EXPECT_EQ(a.width, 64);
  EXPECT_DOUBLE_EQ(a.intrinsics[1].fx, 0.9 * 64);
  EXPECT_DOUBLE_EQ(a.intrinsics[1].fy, 0.9 * 64);
  EXPECT_DOUBLE_EQ(a.intrinsics[1].cx, 31.5);
  EXPECT_DOUBLE_EQ(a.intrinsics[1].cy, 23.5);
  EXPECT_FALSE(a.has_gt_poses());
  EXPECT_EQ(a.Left(0).data, ta.Left(2).data);  // 00000.png is frame 2
  EXPECT_EQ(ReadImageFolder(seqs[1].path).num_frames, 2);
  EXPECT_EQ(ParseDatasetKind("images"), DatasetKind::kImageFolder);
  EXPECT_THROW(ReadImageFolder(dir.path + "/ta"), IoError);  // no images directly inside
  EXPECT_THROW(FindSequences(DatasetKind::kImageFolder, dir.path + "/ta/depth_left"), IoError);
  EXPECT_FALSE(a.has_dynamic_mask());
}

// DAVIS layout: Annotations/<res>/<video>/<stem>.png beside JPEGImages/<res>/<video>/<stem>.jpg become the dynamic
// mask (object = 0 = dynamic, background = 1); a folder that lacks a mask for some image gives none; an explicit
// mask_dir that lacks one is an error naming the file.
TEST(ReadersTest, DavisAnnotationsBecomeTheDynamicMask) {
  testing::ScratchDir dir("readers_davis");
  const std::string img = dir.path + "/DAVIS/JPEGImages/480p/cows", ann = dir.path + "/DAVIS/Annotations/480p/cows";
  std::filesystem::create_directories(img);
  std::filesystem::create_directories(ann);
  for (int i = 0; i < 3; ++i) {
    ImageU8 rgb(16, 12, 3, uint8_t(40 * i)), m(16, 12, 1, 0);
    for (int y = 2; y < 6; ++y)
      for (int x = 3 + i; x < 9 + i; ++x) m.at(y, x) = 255;  // the object moves right by 1 px per frame
    WriteTextFile(img + "/0000" + std::to_string(i) + ".png", EncodePng(rgb));
    WriteTextFile(ann + "/0000" + std::to_string(i) + ".png", EncodePng(m));
  }
  const Sequence s = ReadImageFolder(img);
  ASSERT_TRUE(s.has_dynamic_mask());
  const ImageU8 m1 = s.load_dynamic_mask(1);
  int dynamic = 0;
  for (int y = 0; y < 12; ++y)
    for (int x = 0; x < 16; ++x) {
      const bool obj = y >= 2 && y < 6 && x >= 4 && x < 10;
      EXPECT_EQ(m1.at(y, x), obj ? 0 : 1) << x << "," << y;
      dynamic += m1.at(y, x) == 0;
    }
  EXPECT_EQ(dynamic, 24);
  std::filesystem::remove(ann + "/00002.png");
  EXPECT_FALSE(ReadImageFolder(img).has_dynamic_mask());
  ImageFolderOptions o;
  o.mask_dir = ann;
  try {
    ReadImageFolder(img, "", o);
    ADD_FAILURE() << "no error for a missing mask";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("00002.png"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace data
}  // namespace d3flow
