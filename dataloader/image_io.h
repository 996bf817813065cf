// The one image codec interface of d3flow: PNG / JPEG decode of files and of in-memory bytes (dataset readers,
// uploaded frames of the service) and PNG encode (the client's uploads). Two backends behind it, chosen by the
// build: OpenCV's imgcodecs when D3FLOW_WITH_OPENCV is on (the behaviour of every earlier build, bit for bit), and
// the header-only stb_image plus a zlib PNG writer otherwise (the GPU machine: no OpenCV). Callers never see which;
// ImageCodecName() says it. Channel order on our side is always RGB(A).
//
// Differences between the backends (documented, tested in tests/dataloader/image_io_test):
//  * PNG decodes are identical (lossless); 16-bit PNGs decode to the same values.
//  * JPEG decodes can differ by a few grey levels (libjpeg-turbo's and stb's IDCT / chroma upsampling differ):
//    a TUM frame, 96.4 % of the bytes identical, max 3, mean 0.048 (docs/data.md).
//  * stb never applies EXIF orientation; OpenCV's file read (ReadImageFile, kColor) does. Byte decodes
//    (DecodeImage) ignore EXIF in both.
//  * PNG encodes differ in bytes (compression), not in the pixels they decode to.
//  * kGrayAnyDepth of a colour image: stb's grey weights (77, 150, 29)/256 vs OpenCV's BT.601 fixed point.
//  * Untrusted bytes (uploads): the sanitizer stage fuzzes the OpenCV backend; the stb backend is not fuzzed here.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "dataloader/image.h"

namespace d3flow {
namespace data {

enum class ImageRead {
  kColor,         // always 3-channel RGB, 8-bit (gray replicated, alpha dropped, 16-bit -> high byte); OpenCV IMREAD_COLOR
  kUnchanged,     // the file's channels (1, 3 or 4; gray+alpha -> RGBA) and bit depth (8 or 16); IMREAD_UNCHANGED
  kGrayAnyDepth,  // 1 channel, the file's bit depth (colour converted to grey); IMREAD_ANYDEPTH
};

// A decoded image: samples in u8 (bit_depth 8) or u16 (bit_depth 16), H x W x C interleaved, RGB(A) order.
struct DecodedImage {
  int width = 0, height = 0, channels = 0, bit_depth = 8;
  std::vector<uint8_t> u8;
  std::vector<uint16_t> u16;
  // Sample (y, x, c) as an integer whatever the depth.
  int at(int y, int x, int c = 0) const {
    const size_t i = (size_t(y) * size_t(width) + size_t(x)) * size_t(channels) + size_t(c);
    return bit_depth == 16 ? int(u16[i]) : int(u8[i]);
  }
};

// "opencv" or "stb" (the backend this build decodes with).
const char* ImageCodecName();

// Decodes PNG / JPEG bytes. Returns false and sets *error (the decoder's reason) when they are not a decodable
// image. EXIF orientation is ignored. No size limit here beyond the decoders' own: probe the header first for
// untrusted input (server/image_codec.h).
bool DecodeImage(const uint8_t* data, size_t size, ImageRead mode, DecodedImage* out, std::string* error);

// Reads and decodes a file. Throws IoError(path, "missing image") / IoError(path, "cannot decode image (...)");
// with want_w > 0 also IoError(path, "image is WxH, expected ...") when the size differs.
DecodedImage ReadImageFile(const std::string& path, ImageRead mode, int want_w = 0, int want_h = 0);

// ReadImageFile(kColor) as an RGB u8 image.
ImageU8 ReadRgbFile(const std::string& path, int want_w = 0, int want_h = 0);

// Lossless PNG of an 8-bit image with 1, 3 (RGB) or 4 (RGBA) channels / of a 16-bit single-channel image.
// Fast compression (level 1). InvalidArgument on a bad channel count or size.
std::string EncodePng(const ImageU8& image);
std::string EncodePng16(const ImageU16& image);

// Writes `image` (1 or 3 channels, 8 bit) to `path`, PNG or JPEG by the extension (.png / .jpg / .jpeg);
// jpeg_quality 1..100 for JPEG (0 = the backend's default). IoError naming the path when it cannot be written.
void WriteImageFile(const std::string& path, const ImageU8& image, int jpeg_quality = 0);
// A 16-bit single-channel PNG file (depth maps).
void WritePng16File(const std::string& path, const ImageU16& image);

}  // namespace data
}  // namespace d3flow
