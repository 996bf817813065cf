// The shard JPEG codec over d3flow's stb build (dataloader/stb.h; its PNG decoder is not used here: DecodeJpeg
// accepts JPEG streams only, as before).
#include "dataloader/jpeg.h"

#include <cstring>

#include "common/error.h"

#include "dataloader/stb.h"

namespace d3flow {
namespace data {

namespace {
void Append(void* ctx, void* data, int size) {
  auto* v = static_cast<std::vector<uint8_t>*>(ctx);
  const auto* p = static_cast<const uint8_t*>(data);
  v->insert(v->end(), p, p + size);
}
}  // namespace

std::vector<uint8_t> EncodeJpeg(const ImageU8& im, int quality) {
  if (quality < 1 || quality > 100)
    throw InvalidArgument(OptionError("EncodeJpeg", "quality", std::to_string(quality), "1 <= quality <= 100"));
  if (im.empty() || (im.channels != 1 && im.channels != 3))
    throw InvalidArgument("EncodeJpeg: image must be non-empty with 1 or 3 channels");
  std::vector<uint8_t> out;
  out.reserve(im.size() / 4);
  if (!stbi_write_jpg_to_func(&Append, &out, im.width, im.height, im.channels, im.data.data(), quality))
    throw InvalidArgument("EncodeJpeg: stb_image_write failed");
  return out;
}

bool DecodeJpeg(const uint8_t* data, size_t size, int channels, ImageU8* out, std::string* error) {
  if (size == 0 || size > size_t(1) << 30) {
    if (error) *error = "empty or oversized JPEG stream";
    return false;
  }
  if (size < 2 || data[0] != 0xFF || data[1] != 0xD8) {  // no SOI marker: not a JPEG (stb also reads PNG)
    if (error) *error = "not a decodable JPEG (unknown image type)";
    return false;
  }
  int w = 0, h = 0, c = 0;
  stbi_uc* px = stbi_load_from_memory(data, int(size), &w, &h, &c, channels);
  if (!px) {
    if (error) *error = std::string("not a decodable JPEG (") + stbi_failure_reason() + ")";
    return false;
  }
  *out = ImageU8(w, h, channels);
  std::memcpy(out->data.data(), px, size_t(w) * size_t(h) * size_t(channels));
  stbi_image_free(px);
  return true;
}

}  // namespace data
}  // namespace d3flow
