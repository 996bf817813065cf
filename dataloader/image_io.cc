// Backends of dataloader/image_io.h: OpenCV imgcodecs (D3FLOW_IMAGE_IO_OPENCV) or stb_image + a zlib PNG writer.
#include "dataloader/image_io.h"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <iterator>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/jpeg.h"

#ifdef D3FLOW_IMAGE_IO_OPENCV
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#else
#include <zlib.h>
#include "dataloader/stb.h"
#endif

namespace d3flow {
namespace data {

namespace {

void CheckSize(const DecodedImage& m, const std::string& path, int want_w, int want_h) {
  if (want_w > 0 && (m.width != want_w || m.height != want_h))
    throw IoError(path, "image is " + std::to_string(m.width) + "x" + std::to_string(m.height) + ", expected " +
                            std::to_string(want_w) + "x" + std::to_string(want_h));
}

#ifdef D3FLOW_IMAGE_IO_OPENCV

int CvFlags(ImageRead mode, bool ignore_exif) {
  int f = mode == ImageRead::kColor ? cv::IMREAD_COLOR
          : mode == ImageRead::kUnchanged ? cv::IMREAD_UNCHANGED
                                          : cv::IMREAD_ANYDEPTH;
  if (ignore_exif && mode != ImageRead::kUnchanged) f |= cv::IMREAD_IGNORE_ORIENTATION;
  return f;
}

// cv::Mat (BGR/BGRA order) -> DecodedImage (RGB/RGBA order).
bool FromMat(cv::Mat m, DecodedImage* out, std::string* error) {
  if (m.depth() != CV_8U && m.depth() != CV_16U) {
    if (error) *error = "unsupported sample depth (expected 8 or 16 bit)";
    return false;
  }
  if (m.channels() == 3) cv::cvtColor(m, m, cv::COLOR_BGR2RGB);
  else if (m.channels() == 4) cv::cvtColor(m, m, cv::COLOR_BGRA2RGBA);
  else if (m.channels() != 1) {
    if (error) *error = "unsupported channel count " + std::to_string(m.channels());
    return false;
  }
  out->width = m.cols;
  out->height = m.rows;
  out->channels = m.channels();
  out->bit_depth = m.depth() == CV_16U ? 16 : 8;
  const size_t row = size_t(m.cols) * size_t(m.channels());
  if (out->bit_depth == 8) {
    out->u8.resize(row * size_t(m.rows));
    out->u16.clear();
    for (int y = 0; y < m.rows; ++y) std::memcpy(&out->u8[row * size_t(y)], m.ptr(y), row);
  } else {
    out->u16.resize(row * size_t(m.rows));
    out->u8.clear();
    for (int y = 0; y < m.rows; ++y) std::memcpy(&out->u16[row * size_t(y)], m.ptr(y), row * 2);
  }
  return true;
}

#else  // stb

std::string ReadBytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot open image");
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

bool StbDecode(const uint8_t* data, size_t size, ImageRead mode, DecodedImage* out, std::string* error) {
  if (size == 0 || size > (size_t(1) << 30)) {
    if (error) *error = "empty or oversized image";
    return false;
  }
  const int n = int(size);
  int w = 0, h = 0, c = 0;
  if (!stbi_info_from_memory(data, n, &w, &h, &c)) {
    if (error) *error = std::string("not a PNG/JPEG (") + stbi_failure_reason() + ")";
    return false;
  }
  const bool is16 = stbi_is_16_bit_from_memory(data, n) != 0;
  int req = 0;
  if (mode == ImageRead::kColor) req = 3;
  else if (mode == ImageRead::kGrayAnyDepth) req = 1;
  else req = c == 2 ? 4 : 0;  // gray+alpha -> RGBA, as OpenCV's IMREAD_UNCHANGED
  const bool want16 = is16 && mode != ImageRead::kColor;
  void* px = want16 ? static_cast<void*>(stbi_load_16_from_memory(data, n, &w, &h, &c, req))
                    : static_cast<void*>(stbi_load_from_memory(data, n, &w, &h, &c, req));
  if (!px) {
    if (error) *error = std::string("decode failed (") + stbi_failure_reason() + ")";
    return false;
  }
  const int ch = req ? req : c;
  const size_t count = size_t(w) * size_t(h) * size_t(ch);
  out->width = w;
  out->height = h;
  out->channels = ch;
  out->bit_depth = want16 ? 16 : 8;
  if (want16) {
    out->u16.assign(static_cast<const uint16_t*>(px), static_cast<const uint16_t*>(px) + count);
    out->u8.clear();
  } else {
    out->u8.assign(static_cast<const uint8_t*>(px), static_cast<const uint8_t*>(px) + count);
    out->u16.clear();
  }
  stbi_image_free(px);
  return true;
}

// ---- PNG writer (zlib): signature, IHDR, one IDAT (filter 0 rows, deflate level 1), IEND. ----
void PutBe32(std::string* s, uint32_t v) {
  for (int k = 3; k >= 0; --k) s->push_back(char((v >> (8 * k)) & 0xFF));
}
void Chunk(std::string* png, const char* type, const std::string& body) {
  PutBe32(png, uint32_t(body.size()));
  const size_t start = png->size();
  png->append(type, 4);
  png->append(body);
  const uLong crc = crc32(0L, reinterpret_cast<const Bytef*>(png->data() + start), uInt(png->size() - start));
  PutBe32(png, uint32_t(crc));
}
std::string WritePng(int w, int h, int channels, int bit_depth, const uint8_t* rows_be) {
  static const int kColorType[5] = {0, 0, 4, 2, 6};  // gray, gray+alpha, RGB, RGBA
  const size_t row = size_t(w) * size_t(channels) * size_t(bit_depth / 8);
  std::string raw;
  raw.reserve((row + 1) * size_t(h));
  for (int y = 0; y < h; ++y) {
    raw.push_back('\0');  // filter type 0 (None)
    raw.append(reinterpret_cast<const char*>(rows_be + row * size_t(y)), row);
  }
  uLongf zlen = compressBound(uLong(raw.size()));
  std::string z(zlen, '\0');
  if (compress2(reinterpret_cast<Bytef*>(&z[0]), &zlen, reinterpret_cast<const Bytef*>(raw.data()), uLong(raw.size()),
                1) != Z_OK)
    throw InvalidArgument("EncodePng: zlib compress failed");
  z.resize(zlen);
  std::string ihdr;
  PutBe32(&ihdr, uint32_t(w));
  PutBe32(&ihdr, uint32_t(h));
  ihdr.push_back(char(bit_depth));
  ihdr.push_back(char(kColorType[channels]));
  ihdr.append(3, '\0');  // deflate, adaptive filtering, no interlace
  std::string png("\x89PNG\r\n\x1a\n", 8);
  Chunk(&png, "IHDR", ihdr);
  Chunk(&png, "IDAT", z);
  Chunk(&png, "IEND", "");
  return png;
}

#endif

void CheckEncodable(int w, int h, int c, size_t n, bool allow_color, const char* fn) {
  if (w <= 0 || h <= 0 || size_t(w) * size_t(h) * size_t(c) != n || !(c == 1 || (allow_color && (c == 3 || c == 4))))
    throw InvalidArgument(std::string(fn) + ": expected a non-empty image with " +
                          (allow_color ? "1, 3 or 4 channels" : "1 channel") + ", got " + std::to_string(w) + "x" +
                          std::to_string(h) + "x" + std::to_string(c));
}

}  // namespace

const char* ImageCodecName() {
#ifdef D3FLOW_IMAGE_IO_OPENCV
  return "opencv";
#else
  return "stb";
#endif
}

bool DecodeImage(const uint8_t* data, size_t size, ImageRead mode, DecodedImage* out, std::string* error) {
#ifdef D3FLOW_IMAGE_IO_OPENCV
  if (size == 0) {
    if (error) *error = "empty image";
    return false;
  }
  cv::Mat m;
  try {
    const cv::Mat buf(1, int(size), CV_8U, const_cast<uint8_t*>(data));
    m = cv::imdecode(buf, CvFlags(mode, true));
  } catch (const cv::Exception& e) {
    if (error) *error = e.what();
    return false;
  }
  if (m.empty()) {
    if (error) *error = "not a PNG/JPEG of " + std::to_string(size) + " bytes";
    return false;
  }
  return FromMat(m, out, error);
#else
  return StbDecode(data, size, mode, out, error);
#endif
}

DecodedImage ReadImageFile(const std::string& path, ImageRead mode, int want_w, int want_h) {
  if (!IsFile(path)) throw IoError(path, "missing image");
  DecodedImage out;
  std::string why;
#ifdef D3FLOW_IMAGE_IO_OPENCV
  cv::Mat m;
  try {
    m = cv::imread(path, CvFlags(mode, false));
  } catch (const cv::Exception& e) {
    throw IoError(path, std::string("cannot decode image: ") + e.what());
  }
  if (m.empty()) throw IoError(path, "cannot decode image (corrupt or not an image)");
  if (!FromMat(m, &out, &why)) throw IoError(path, "cannot decode image (" + why + ")");
#else
  const std::string bytes = ReadBytes(path);
  if (!StbDecode(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), mode, &out, &why))
    throw IoError(path, "cannot decode image (corrupt or not an image: " + why + ")");
#endif
  CheckSize(out, path, want_w, want_h);
  return out;
}

ImageU8 ReadRgbFile(const std::string& path, int want_w, int want_h) {
  DecodedImage m = ReadImageFile(path, ImageRead::kColor, want_w, want_h);
  ImageU8 out;
  out.width = m.width;
  out.height = m.height;
  out.channels = 3;
  out.data = std::move(m.u8);
  return out;
}

std::string EncodePng(const ImageU8& im) {
  CheckEncodable(im.width, im.height, im.channels, im.data.size(), true, "EncodePng");
#ifdef D3FLOW_IMAGE_IO_OPENCV
  const int type = im.channels == 1 ? CV_8UC1 : im.channels == 3 ? CV_8UC3 : CV_8UC4;
  cv::Mat m(im.height, im.width, type, const_cast<uint8_t*>(im.data.data()));
  cv::Mat bgr;  // a new buffer: converting into a header of `m` would rewrite the caller's (const) pixels
  if (im.channels == 3) cv::cvtColor(m, bgr, cv::COLOR_RGB2BGR);
  else if (im.channels == 4) cv::cvtColor(m, bgr, cv::COLOR_RGBA2BGRA);
  else bgr = m;
  std::vector<uint8_t> buf;
  cv::imencode(".png", bgr, buf, {cv::IMWRITE_PNG_COMPRESSION, 1});
  return std::string(buf.begin(), buf.end());
#else
  return WritePng(im.width, im.height, im.channels, 8, im.data.data());
#endif
}

std::string EncodePng16(const ImageU16& im) {
  CheckEncodable(im.width, im.height, im.channels, im.data.size(), false, "EncodePng16");
#ifdef D3FLOW_IMAGE_IO_OPENCV
  cv::Mat m(im.height, im.width, CV_16UC1, const_cast<uint16_t*>(im.data.data()));
  std::vector<uint8_t> buf;
  cv::imencode(".png", m, buf, {cv::IMWRITE_PNG_COMPRESSION, 1});
  return std::string(buf.begin(), buf.end());
#else
  std::vector<uint8_t> be(im.data.size() * 2);
  for (size_t i = 0; i < im.data.size(); ++i) {
    be[2 * i] = uint8_t(im.data[i] >> 8);
    be[2 * i + 1] = uint8_t(im.data[i] & 0xFF);
  }
  return WritePng(im.width, im.height, 1, 16, be.data());
#endif
}

namespace {
bool EndsWith(const std::string& s, const std::string& suf) {
  return s.size() >= suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0;
}
#ifndef D3FLOW_IMAGE_IO_OPENCV
void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), std::streamsize(bytes.size()));
  if (!f) throw IoError(path, "cannot write image");
}
#endif
}  // namespace

void WriteImageFile(const std::string& path, const ImageU8& img, int jpeg_quality) {
  const bool jpeg = EndsWith(path, ".jpg") || EndsWith(path, ".jpeg");
  if (!jpeg && !EndsWith(path, ".png")) throw IoError(path, "cannot write image: extension is not .png/.jpg/.jpeg");
  CheckEncodable(img.width, img.height, img.channels, img.data.size(), true, "WriteImageFile");
#ifdef D3FLOW_IMAGE_IO_OPENCV
  cv::Mat m(img.height, img.width, img.channels == 3 ? CV_8UC3 : img.channels == 4 ? CV_8UC4 : CV_8UC1,
            const_cast<uint8_t*>(img.data.data()));
  cv::Mat out;  // a new buffer (see EncodePng)
  if (img.channels == 3) cv::cvtColor(m, out, cv::COLOR_RGB2BGR);
  else if (img.channels == 4) cv::cvtColor(m, out, cv::COLOR_RGBA2BGRA);
  else out = m;
  std::vector<int> params;
  if (jpeg && jpeg_quality > 0) params = {cv::IMWRITE_JPEG_QUALITY, jpeg_quality};
  bool ok = false;
  try {
    ok = cv::imwrite(path, out, params);
  } catch (const cv::Exception& e) {
    throw IoError(path, std::string("cannot write image: ") + e.what());
  }
  if (!ok) throw IoError(path, "cannot write image");
#else
  if (jpeg) {
    if (img.channels == 4) throw IoError(path, "cannot write image: JPEG of an RGBA image");
    const std::vector<uint8_t> b = EncodeJpeg(img, jpeg_quality > 0 ? jpeg_quality : 95);
    WriteBytes(path, std::string(b.begin(), b.end()));
  } else {
    WriteBytes(path, EncodePng(img));
  }
#endif
}

void WritePng16File(const std::string& path, const ImageU16& img) {
  CheckEncodable(img.width, img.height, img.channels, img.data.size(), false, "WritePng16File");
#ifdef D3FLOW_IMAGE_IO_OPENCV
  cv::Mat m(img.height, img.width, CV_16UC1, const_cast<uint16_t*>(img.data.data()));
  if (!cv::imwrite(path, m)) throw IoError(path, "cannot write image");
#else
  WriteBytes(path, EncodePng16(img));
#endif
}

}  // namespace data
}  // namespace d3flow
