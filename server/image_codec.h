// Encoded frame images (PNG / JPEG) <-> data::Image, via OpenCV's codecs; RGB channel order on our side.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "dataloader/image.h"

namespace d3flow {
namespace server {

// Decodes an 8-bit PNG/JPEG (gray, RGB or RGBA) to RGB u8 [H,W,3]. Throws d3flow::InvalidArgument naming
// `what` (e.g. "frame 3 left") when the bytes are not a decodable image.
data::ImageU8 DecodeRgb(const std::string& bytes, const std::string& what);
// Reads only the size of an encoded image (full decode; OpenCV has no header-only API). Same errors.
void DecodedSize(const std::string& bytes, const std::string& what, int* width, int* height);
// Decodes a 16-bit (or 8-bit) single-channel PNG depth map to metres: value / depth_scale, 0 = invalid.
data::ImageF32 DecodeDepth(const std::string& bytes, double depth_scale, const std::string& what);

// PNG encodings for the client (lossless). Depth in metres -> uint16 value = round(depth * depth_scale).
std::string EncodePngRgb(const data::ImageU8& rgb);
std::string EncodePngDepth(const data::ImageF32& depth_m, double depth_scale);

}  // namespace server
}  // namespace d3flow
