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
  // Object masks of the DAVIS layout (<root>/JPEGImages/<res>/<video>/00000.jpg beside
  // <root>/Annotations/<res>/<video>/00000.png), or o.mask_dir: a PNG per image with the same stem, any colour
  // > 127 = the moving object. They become the sequence's dynamic mask (1 = static, 0 = dynamic), i.e. gt/ -- read
  // only to measure M_d against them (`d3flow mask-iou`), never by self-supervised training.
  std::string mask_dir = o.mask_dir;
  if (mask_dir.empty()) {
    const fs::path vid = fs::path(dir), res = vid.parent_path(), jpeg = res.parent_path();
    if (jpeg.filename() == "JPEGImages") {
      const fs::path ann = jpeg.parent_path() / "Annotations" / res.filename() / vid.filename();
      if (IsDir(ann.string())) mask_dir = ann.string();
    }
  }
  if (!mask_dir.empty()) {
    if (!IsDir(mask_dir)) throw IoError(mask_dir, "mask folder not found");
    std::vector<std::string> masks;
    for (const auto& f : files) {
      const std::string m = mask_dir + "/" + fs::path(f).stem().string() + ".png";
      if (!fs::exists(m)) {
        if (!o.mask_dir.empty()) throw IoError(m, "no mask for image " + f);
        masks.clear();  // an incomplete DAVIS annotation folder (e.g. only the first frame): no masks
        break;
      }
      masks.push_back(m);
    }
    if (!masks.empty()) {
      auto mp = std::make_shared<std::vector<std::string>>(std::move(masks));
      s.load_dynamic_mask = [mp, W, H](int i) { return MaskFromPng((*mp)[size_t(i)], W, H, /*dynamic_visible=*/true); };
    }
  }
  s.Validate();
  return s;
}

}  // namespace data
}  // namespace d3flow
