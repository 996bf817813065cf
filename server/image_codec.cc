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

cv::Mat DecodeAny(const std::string& bytes, int flags, const std::string& what) {
  if (bytes.empty()) throw InvalidArgument(what + ": empty image bytes");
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

data::ImageU8 DecodeRgb(const std::string& bytes, const std::string& what) {
  cv::Mat m = DecodeAny(bytes, cv::IMREAD_COLOR, what);  // always 3-channel BGR 8-bit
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
  cv::Mat m = DecodeAny(bytes, cv::IMREAD_ANYDEPTH, what);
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
