// PNG/JPEG decode and PNG encode for uploaded frames, through the one codec interface dataloader/image_io.h
// (OpenCV's imgcodecs in OpenCV builds, stb_image + a zlib PNG writer otherwise). The header probe is our own.
#include "server/image_codec.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "common/error.h"
#include "dataloader/image_io.h"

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

data::DecodedImage DecodeAny(const std::string& bytes, data::ImageRead mode, const std::string& what) {
  if (bytes.empty()) throw InvalidArgument(what + ": empty image bytes");
  int pw = 0, ph = 0;
  ProbeImageSize(bytes, what, &pw, &ph);
  if (int64_t(pw) * ph > kMaxDecodePixels) {
    Undecodable(what, std::to_string(pw) + "x" + std::to_string(ph) + " is above the decoder limit of " +
                          std::to_string(kMaxDecodePixels) + " pixels");
  }
  data::DecodedImage m;
  std::string why;
  if (!data::DecodeImage(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), mode, &m, &why))
    Undecodable(what, why);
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
  // Always 3-channel RGB 8-bit; EXIF orientation ignored, so the size is the header's (what uploads are checked by).
  data::DecodedImage m = DecodeAny(bytes, data::ImageRead::kColor, what);
  if (m.bit_depth != 8 || m.channels != 3) throw InvalidArgument(what + ": expected an 8-bit image");
  data::ImageU8 out;
  out.width = m.width;
  out.height = m.height;
  out.channels = 3;
  out.data = std::move(m.u8);
  return out;
}

void DecodedSize(const std::string& bytes, const std::string& what, int* width, int* height) {
  const data::DecodedImage m = DecodeAny(bytes, data::ImageRead::kUnchanged, what);
  *width = m.width;
  *height = m.height;
}

data::ImageF32 DecodeDepth(const std::string& bytes, double depth_scale, const std::string& what) {
  const data::DecodedImage m = DecodeAny(bytes, data::ImageRead::kGrayAnyDepth, what);
  if (m.channels != 1 || (m.bit_depth != 16 && m.bit_depth != 8)) {
    throw InvalidArgument(what + ": depth must be a single-channel 8/16-bit PNG");
  }
  // float(v) * float(1 / depth_scale): what cv::Mat::convertTo(CV_32F, 1 / depth_scale) computed before.
  const float alpha = float(1.0 / depth_scale);
  data::ImageF32 out(m.width, m.height, 1);
  for (size_t i = 0; i < out.data.size(); ++i)
    out.data[i] = float(m.bit_depth == 16 ? m.u16[i] : m.u8[i]) * alpha;
  return out;
}

std::string EncodePngRgb(const data::ImageU8& rgb) {
  if (rgb.channels != 3) throw InvalidArgument("EncodePngRgb: expected 3 channels, got " +
                                               std::to_string(rgb.channels));
  return data::EncodePng(rgb);
}

std::string EncodePngDepth(const data::ImageF32& depth_m, double depth_scale) {
  data::ImageU16 m(depth_m.width, depth_m.height, 1);
  for (int y = 0; y < depth_m.height; ++y) {
    for (int x = 0; x < depth_m.width; ++x) {
      const double v = std::round(double(depth_m.at(y, x)) * depth_scale);
      m.at(y, x) = std::isfinite(v) && v > 0 ? uint16_t(std::min(v, 65535.0)) : uint16_t(0);
    }
  }
  return data::EncodePng16(m);
}

}  // namespace server
}  // namespace d3flow
