// OpenCV-backed PNG/JPEG decode and PNG encode for uploaded frames.
#include "server/image_codec.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "common/error.h"

namespace d3flow {
namespace server {
namespace {

[[noreturn]] void Undecodable(const std::string& what, const std::string& why) {
  throw InvalidArgument(what + ": undecodable image (" + why + ")");
}

uint32_t Be32(const unsigned char* p) { return uint32_t(p[0]) << 24 | uint32_t(p[1]) << 16 | uint32_t(p[2]) << 8 | p[3]; }
uint32_t Be16(const unsigned char* p) { return uint32_t(p[0]) << 8 | p[1]; }

void ProbePng(const unsigned char* b, size_t n, const std::string& what, int* w, int* h) {
  // signature (8) + IHDR chunk: length (4) = 13, "IHDR", width (4), height (4), ...
  if (n < 33) Undecodable(what, "truncated PNG header");
  if (Be32(b + 8) != 13 || std::memcmp(b + 12, "IHDR", 4) != 0) Undecodable(what, "PNG without an IHDR chunk first");
  const uint32_t pw = Be32(b + 16), ph = Be32(b + 20);
  if (pw == 0 || ph == 0 || pw > 0x7fffffffu || ph > 0x7fffffffu) {
    Undecodable(what, "PNG size " + std::to_string(pw) + "x" + std::to_string(ph));
  }
  *w = int(pw);
  *h = int(ph);
}

void ProbeJpeg(const unsigned char* b, size_t n, const std::string& what, int* w, int* h) {
  size_t i = 2;  // after SOI
  while (i < n) {
    if (b[i] != 0xFF) Undecodable(what, "JPEG marker expected at byte " + std::to_string(i));
    while (i < n && b[i] == 0xFF) ++i;  // fill bytes
    if (i >= n) break;
    const unsigned char m = b[i++];
    if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) continue;  // no length field
    if (m == 0xD9 || m == 0xDA) Undecodable(what, "JPEG without a frame header before the scan");
    if (i + 2 > n) break;
    const size_t len = Be16(b + i);
    if (len < 2) Undecodable(what, "JPEG segment length " + std::to_string(len));
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (len < 7 || i + 7 > n) break;
      const uint32_t jh = Be16(b + i + 3), jw = Be16(b + i + 5);
      if (jw == 0 || jh == 0) Undecodable(what, "JPEG size " + std::to_string(jw) + "x" + std::to_string(jh));
      *w = int(jw);
      *h = int(jh);
      return;
    }
    i += len;
  }
  Undecodable(what, "truncated JPEG header");
}

cv::Mat DecodeAny(const std::string& bytes, int flags, const std::string& what) {
  if (bytes.empty()) throw InvalidArgument(what + ": empty image bytes");
  int pw = 0, ph = 0;
  ProbeImageSize(bytes, what, &pw, &ph);
  if (int64_t(pw) * ph > kMaxDecodePixels) {
    Undecodable(what, std::to_string(pw) + "x" + std::to_string(ph) + " is above the decoder limit of " +
                          std::to_string(kMaxDecodePixels) + " pixels");
  }
  cv::Mat m;
  try {
    const cv::Mat buf(1, int(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
    m = cv::imdecode(buf, flags);
  } catch (const cv::Exception& e) {
    throw InvalidArgument(what + ": undecodable image (" + e.what() + ")");
  }
  if (m.empty()) throw InvalidArgument(what + ": undecodable image (not a PNG/JPEG of " +
                                       std::to_string(bytes.size()) + " bytes)");
  return m;
}

}  // namespace

void ProbeImageSize(const std::string& bytes, const std::string& what, int* width, int* height) {
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  if (n >= 8 && std::memcmp(b, kPng, 8) == 0) return ProbePng(b, n, what, width, height);
  if (n >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF) return ProbeJpeg(b, n, what, width, height);
  Undecodable(what, "not a PNG/JPEG of " + std::to_string(n) + " bytes");
}

data::ImageU8 DecodeRgb(const std::string& bytes, const std::string& what) {
  // Always 3-channel BGR 8-bit; EXIF orientation ignored, so the size is the header's (what uploads are checked by).
  cv::Mat m = DecodeAny(bytes, cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION, what);
  if (m.depth() != CV_8U) throw InvalidArgument(what + ": expected an 8-bit image");
  cv::Mat rgb;
  cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
  data::ImageU8 out(rgb.cols, rgb.rows, 3);
  for (int y = 0; y < rgb.rows; ++y) std::memcpy(&out.at(y, 0), rgb.ptr<uint8_t>(y), size_t(rgb.cols) * 3);
  return out;
}

void DecodedSize(const std::string& bytes, const std::string& what, int* width, int* height) {
  cv::Mat m = DecodeAny(bytes, cv::IMREAD_UNCHANGED, what);
  *width = m.cols;
  *height = m.rows;
}

data::ImageF32 DecodeDepth(const std::string& bytes, double depth_scale, const std::string& what) {
  cv::Mat m = DecodeAny(bytes, cv::IMREAD_ANYDEPTH | cv::IMREAD_IGNORE_ORIENTATION, what);
  if (m.channels() != 1 || (m.depth() != CV_16U && m.depth() != CV_8U)) {
    throw InvalidArgument(what + ": depth must be a single-channel 8/16-bit PNG");
  }
  cv::Mat f;
  m.convertTo(f, CV_32F, 1.0 / depth_scale);
  data::ImageF32 out(f.cols, f.rows, 1);
  for (int y = 0; y < f.rows; ++y) std::memcpy(&out.at(y, 0), f.ptr<float>(y), size_t(f.cols) * sizeof(float));
  return out;
}

std::string EncodePngRgb(const data::ImageU8& rgb) {
  if (rgb.channels != 3) throw InvalidArgument("EncodePngRgb: expected 3 channels, got " +
                                               std::to_string(rgb.channels));
  cv::Mat m(rgb.height, rgb.width, CV_8UC3, const_cast<uint8_t*>(rgb.data.data()));
  cv::Mat bgr;
  cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> buf;
  cv::imencode(".png", bgr, buf, {cv::IMWRITE_PNG_COMPRESSION, 1});
  return std::string(buf.begin(), buf.end());
}

std::string EncodePngDepth(const data::ImageF32& depth_m, double depth_scale) {
  cv::Mat m(depth_m.height, depth_m.width, CV_16UC1);
  for (int y = 0; y < depth_m.height; ++y) {
    for (int x = 0; x < depth_m.width; ++x) {
      const double v = std::round(double(depth_m.at(y, x)) * depth_scale);
      m.at<uint16_t>(y, x) = std::isfinite(v) && v > 0 ? uint16_t(std::min(v, 65535.0)) : uint16_t(0);
    }
  }
  std::vector<uint8_t> buf;
  cv::imencode(".png", m, buf, {cv::IMWRITE_PNG_COMPRESSION, 1});
  return std::string(buf.begin(), buf.end());
}

}  // namespace server
}  // namespace d3flow
