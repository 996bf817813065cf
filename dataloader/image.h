// Plain interleaved image buffers (row-major, H x W x C) shared by the readers, the generator and the shards.
// OpenCV- and torch-free so the shard reader builds on the GPU machine without OpenCV.
#pragma once

#include <cstdint>
#include <vector>

namespace d3flow {
namespace data {

// An H x W x C image of T, row-major, channels interleaved: value(y, x, c) = data[(y * W + x) * C + c].
template <typename T>
struct Image {
  int width = 0;
  int height = 0;
  int channels = 0;
  std::vector<T> data;

  Image() = default;
  Image(int w, int h, int c, T fill = T()) : width(w), height(h), channels(c), data(size_t(w) * h * c, fill) {}
  bool empty() const { return data.empty(); }
  size_t size() const { return data.size(); }
  T& at(int y, int x, int c = 0) { return data[(size_t(y) * width + x) * channels + c]; }
  const T& at(int y, int x, int c = 0) const { return data[(size_t(y) * width + x) * channels + c]; }
};

using ImageU8 = Image<uint8_t>;
using ImageU16 = Image<uint16_t>;
using ImageF32 = Image<float>;

}  // namespace data
}  // namespace d3flow
