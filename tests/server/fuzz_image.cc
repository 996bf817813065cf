// libFuzzer target: frame decoding (server/image_codec.h) from raw bytes, the way an upload is checked: the
// header probe (PNG IHDR / JPEG SOF), the size limit, then the full decodes (colour, depth, size). A finding is a
// crash, a sanitizer report, a decode whose size differs from the probed one, or any exception other than
// InvalidArgument.
//
// Seeds: D3FLOW_FUZZ_WRITE_SEEDS=<dir> server_fuzz_image  writes the committed corpus (tests/server/fuzz_corpus/).
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "common/error.h"
#include "server/image_codec.h"

namespace {

using namespace d3flow;
using namespace d3flow::server;

void WriteSeeds(const std::string& dir) {
  auto put = [&](const std::string& name, const std::string& bytes) {
    std::ofstream(dir + "/" + name, std::ios::binary) << bytes;
  };
  data::ImageU8 rgb(16, 12, 3, 0);
  for (size_t k = 0; k < rgb.data.size(); ++k) rgb.data[k] = uint8_t(k * 7);
  put("rgb.png", EncodePngRgb(rgb));
  data::ImageF32 depth(16, 12, 1, 0.f);
  for (size_t k = 0; k < depth.data.size(); ++k) depth.data[k] = 0.5f + 0.01f * float(k);
  put("depth16.png", EncodePngDepth(depth, 1000));
  auto encode = [](const cv::Mat& m, const std::string& ext) {
    std::vector<uint8_t> buf;
    cv::imencode(ext, m, buf);
    return std::string(buf.begin(), buf.end());
  };
  cv::Mat gray(12, 16, CV_8UC1, cv::Scalar(90)), rgba(12, 16, CV_8UC4, cv::Scalar(10, 20, 30, 255));
  cv::Mat color(12, 16, CV_8UC3, cv::Scalar(50, 100, 150));
  put("gray.png", encode(gray, ".png"));
  put("rgba.png", encode(rgba, ".png"));
  put("color.jpg", encode(color, ".jpg"));
  put("gray.jpg", encode(gray, ".jpg"));
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  if (const char* dir = std::getenv("D3FLOW_FUZZ_WRITE_SEEDS")) {
    WriteSeeds(dir);
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  int w = 0, h = 0;
  try {
    ProbeImageSize(bytes, "fuzz", &w, &h);
  } catch (const InvalidArgument&) {
    return 0;
  }
  if (w <= 0 || h <= 0) std::abort();
  if (w > 512 || h > 512) return 0;  // the server's size limit comes before any decode
  try {
    int dw = 0, dh = 0;
    DecodedSize(bytes, "fuzz", &dw, &dh);
    const data::ImageU8 rgb = DecodeRgb(bytes, "fuzz");
    if (rgb.width != dw || rgb.height != dh || rgb.channels != 3) std::abort();
  } catch (const InvalidArgument&) {
  }
  try {
    DecodeDepth(bytes, 1000, "fuzz");
  } catch (const InvalidArgument&) {
  }
  return 0;
}
