// Encoded frame images (PNG / JPEG) <-> data::Image through dataloader/image_io.h (OpenCV or stb); RGB order.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "dataloader/image.h"

namespace d3flow {
namespace server {

// Width and height from the PNG (IHDR) or JPEG (SOFn) header, without decoding: uploads are checked against the
// size limits before any pixel buffer is allocated. Throws d3flow::InvalidArgument "<what>: undecodable image
// (...)" for anything else (other formats, a truncated or malformed header, a zero or absurd size).
void ProbeImageSize(const std::string& bytes, const std::string& what, int* width, int* height);
// The decoders refuse images above this many pixels (probed first), whatever the server limits.
constexpr int64_t kMaxDecodePixels = int64_t(1) << 26;

// Decodes an 8-bit PNG/JPEG (gray, RGB or RGBA) to RGB u8 [H,W,3]. Throws d3flow::InvalidArgument naming
// `what` (e.g. "frame 3 left") when the bytes are not a decodable image.
data::ImageU8 DecodeRgb(const std::string& bytes, const std::string& what);
// The size of an encoded image by a full decode (proves the bytes decode). Same errors.
void DecodedSize(const std::string& bytes, const std::string& what, int* width, int* height);
// Decodes a 16-bit (or 8-bit) single-channel PNG depth map to metres: value / depth_scale, 0 = invalid.
data::ImageF32 DecodeDepth(const std::string& bytes, double depth_scale, const std::string& what);

// PNG encodings for the client (lossless). Depth in metres -> uint16 value = round(depth * depth_scale).
std::string EncodePngRgb(const data::ImageU8& rgb);
std::string EncodePngDepth(const data::ImageF32& depth_m, double depth_scale);

}  // namespace server
}  // namespace d3flow
