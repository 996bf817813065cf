// JPEG encode/decode for shard format version 2, through the header-only stb_image / stb_image_write (Debian's
// libstb-dev in /usr/include/stb, or a copy in .deps/stb on machines without it). No OpenCV, no libjpeg: the GPU
// machine decodes the same bytes with the same code.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "dataloader/image.h"

namespace d3flow {
namespace data {

// Baseline JPEG of a u8 image with 1 or 3 channels; quality 1..100 (stb subsamples chroma 4:2:0 at <= 90).
// InvalidArgument on bad input, IoError-free (memory only).
std::vector<uint8_t> EncodeJpeg(const ImageU8& image, int quality);

// Decodes into `out` with `channels` (1 or 3) channels. Returns false and sets `*error` (stb's reason) when the
// bytes are not a decodable JPEG.
bool DecodeJpeg(const uint8_t* data, size_t size, int channels, ImageU8* out, std::string* error);

}  // namespace data
}  // namespace d3flow
