// dataloader/image_io.h, whichever backend this build has (OpenCV or stb): PNG round trips are lossless (8-bit
// gray / RGB / RGBA, 16-bit), every read mode gives the documented channels and depth, a real JPEG of
// ../shared/data decodes to its size with plausible pixels, and undecodable files are errors naming the file.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "common/error.h"
#include "dataloader/image_io.h"
#include "dataloader/jpeg.h"
#include "tests/shared_data.h"

namespace d3flow {
namespace data {
namespace {

namespace fs = std::filesystem;

fs::path Tmp(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("d3flow_image_io_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d / name;
}

DecodedImage Decode(const std::string& bytes, ImageRead mode) {
  DecodedImage m;
  std::string why;
  EXPECT_TRUE(DecodeImage(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), mode, &m, &why)) << why;
  return m;
}

TEST(ImageIo, PngRoundTripsAreLossless) {
  std::printf("image codec backend: %s\n", ImageCodecName());
  for (int c : {1, 3, 4}) {
    ImageU8 im(37, 21, c);
    for (size_t i = 0; i < im.data.size(); ++i) im.data[i] = uint8_t((i * 131 + 7) % 256);
    const DecodedImage m = Decode(EncodePng(im), ImageRead::kUnchanged);
    ASSERT_EQ(m.width, 37);
    ASSERT_EQ(m.height, 21);
    ASSERT_EQ(m.channels, c);
    ASSERT_EQ(m.bit_depth, 8);
    EXPECT_EQ(m.u8, im.data) << c << " channels";
    const DecodedImage rgb = Decode(EncodePng(im), ImageRead::kColor);
    ASSERT_EQ(rgb.channels, 3);
    EXPECT_EQ(rgb.at(5, 6, 2), c == 1 ? im.at(5, 6, 0) : im.at(5, 6, 2)) << "gray is replicated, alpha dropped";
  }
  ImageU16 d(19, 11, 1);
  for (size_t i = 0; i < d.data.size(); ++i) d.data[i] = uint16_t(i * 977 % 65536);
  const std::string png16 = EncodePng16(d);
  for (ImageRead mode : {ImageRead::kUnchanged, ImageRead::kGrayAnyDepth}) {
    const DecodedImage m = Decode(png16, mode);
    ASSERT_EQ(m.bit_depth, 16);
    ASSERT_EQ(m.channels, 1);
    EXPECT_EQ(m.u16, d.data);
  }
  const DecodedImage m8 = Decode(png16, ImageRead::kColor);
  EXPECT_EQ(m8.bit_depth, 8);
  EXPECT_EQ(m8.at(3, 4, 0), d.at(3, 4) >> 8) << "16-bit -> 8-bit keeps the high byte";
}

TEST(ImageIo, FilesAndErrorsNameThePath) {
  ImageU8 im(16, 8, 3);
  for (size_t i = 0; i < im.data.size(); ++i) im.data[i] = uint8_t(i);
  const std::string png = Tmp("a.png").string(), jpg = Tmp("a.jpg").string(), bad = Tmp("bad.png").string();
  WriteImageFile(png, im);
  EXPECT_EQ(ReadRgbFile(png).data, im.data);
  WriteImageFile(jpg, im, 95);
  const ImageU8 j = ReadRgbFile(jpg, 16, 8);
  EXPECT_EQ(j.width, 16);
  std::ofstream(bad) << "not an image";
  for (const std::string& p : {bad, Tmp("missing.png").string()}) {
    try {
      ReadImageFile(p, ImageRead::kColor);
      ADD_FAILURE() << p << " decoded";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
    }
  }
  try {
    ReadRgbFile(png, 32, 8);
    ADD_FAILURE() << "size mismatch accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("image is 16x8, expected 32x8"), std::string::npos) << e.what();
  }
  DecodedImage m;
  std::string why;
  EXPECT_FALSE(DecodeImage(reinterpret_cast<const uint8_t*>("\x89PNG\r\n\x1a\n"), 8, ImageRead::kColor, &m, &why));
  EXPECT_FALSE(why.empty());
  fs::remove_all(fs::path(png).parent_path());
}

// A real camera JPEG (TUM RGB-D fr1_rpy, 640x480, q90): decodes to its size; a smooth image, so neighbouring
// pixels are close (a wrong decode -- swapped channels aside -- is not).
TEST(ImageIo, RealTumJpegDecodes) {
  D3FLOW_REQUIRE_SHARED_DATA("real/tum_fr1_rpy/rgb");
  const fs::path dir = shared_data::Path("real/tum_fr1_rpy/rgb");
  fs::path first;
  for (const auto& e : fs::directory_iterator(dir))
    if (first.empty() || e.path() < first) first = e.path();
  const ImageU8 im = ReadRgbFile(first.string());
  ASSERT_EQ(im.width, 640);
  ASSERT_EQ(im.height, 480);
  double diff = 0, mean = 0;
  for (int y = 0; y < im.height; ++y)
    for (int x = 1; x < im.width; ++x) {
      diff += std::abs(int(im.at(y, x, 1)) - int(im.at(y, x - 1, 1)));
      mean += im.at(y, x, 1);
    }
  diff /= double(im.height) * (im.width - 1);
  mean /= double(im.height) * (im.width - 1);
  std::printf("%s: mean green %.1f, mean |dx| %.2f (%s)\n", first.filename().c_str(), mean, diff, ImageCodecName());
  // D3FLOW_IMAGE_IO_DUMP=file: the raw RGB bytes, to compare the two backends' JPEG decodes (docs/data.md).
  if (const char* dump = std::getenv("D3FLOW_IMAGE_IO_DUMP"))
    std::ofstream(dump, std::ios::binary).write(reinterpret_cast<const char*>(im.data.data()), std::streamsize(im.size()));
  EXPECT_GT(mean, 20);
  EXPECT_LT(mean, 235);
  EXPECT_LT(diff, 20);
}

}  // namespace
}  // namespace data
}  // namespace d3flow

namespace d3flow {
namespace data {
namespace {

// One stb build (dataloader/stb.h) serves the shard codec and the stb backend: the shard decoder still takes
// JPEG streams only (PNG bytes are refused as before), and a JPEG round-trips through both entry points alike.
TEST(ImageIo, ShardJpegCodecSharesStbAndStaysJpegOnly) {
  ImageU8 img(40, 30, 3);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t((i * 37) % 251);
  const std::string png = EncodePng(img);
  ImageU8 out;
  std::string error;
  EXPECT_FALSE(DecodeJpeg(reinterpret_cast<const uint8_t*>(png.data()), png.size(), 3, &out, &error));
  EXPECT_NE(error.find("not a decodable JPEG"), std::string::npos) << error;
  const std::vector<uint8_t> jpg = EncodeJpeg(img, 90);
  ASSERT_TRUE(DecodeJpeg(jpg.data(), jpg.size(), 3, &out, &error)) << error;
  EXPECT_EQ(out.width, 40);
  EXPECT_EQ(out.height, 30);
  DecodedImage d;
  ASSERT_TRUE(DecodeImage(jpg.data(), jpg.size(), ImageRead::kColor, &d, &error)) << error;
  if (std::string(ImageCodecName()) == "stb") {
    EXPECT_EQ(d.u8, out.data);  // the same decoder
  }
}

}  // namespace
}  // namespace data
}  // namespace d3flow
