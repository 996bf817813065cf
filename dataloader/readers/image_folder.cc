// Plain image folder reader (no poses; guessed intrinsics; readers.h).
#include "dataloader/readers.h"

#include <filesystem>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

Sequence ReadImageFolder(const std::string& dir_in, const std::string& name, const ImageFolderOptions& o) {
  const std::string dir = fs::path(dir_in).lexically_normal().string();
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  if (!(o.focal_factor > 0) || !(o.fps > 0))
    throw InvalidArgument("ImageFolderOptions: focal_factor and fps must be > 0");
  const auto files = ListImages(dir);
  if (files.size() < 2) throw IoError(dir, "holds fewer than 2 images (*.jpg, *.jpeg, *.png)");
  const std::string d = dir + "/";
  Sequence s;
  s.name = name.empty() ? DefaultName(dir) : name;
  s.source_path = dir;
  s.num_frames = int(files.size());
  const ImageU8 first = DecodeRgb(d + files[0], 0, 0);
  const int W = first.width, H = first.height;
  s.width = W;
  s.height = H;
  // Unknown camera: a guess (docs/data.md).
  s.intrinsics.assign(files.size(), Intrinsics{o.focal_factor * W, o.focal_factor * W, (W - 1) / 2.0, (H - 1) / 2.0});
  for (int i = 0; i < s.num_frames; ++i) s.timestamps.push_back(i / o.fps);
  s.load_left = [d, files, W, H](int i) { return DecodeRgb(d + files[size_t(i)], W, H); };
  s.Validate();
  return s;
}

}  // namespace data
}  // namespace d3flow
