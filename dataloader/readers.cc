// Dataset kinds, the dispatch to the readers (dataloader/readers/*.cc) and the discovery of sequence folders.
#include "dataloader/readers.h"

#include <algorithm>
#include <filesystem>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

DatasetKind ParseDatasetKind(const std::string& s) {
  if (s == "tartanair") return DatasetKind::kTartanAir;
  if (s == "pointodyssey") return DatasetKind::kPointOdyssey;
  if (s == "tum") return DatasetKind::kTum;
  if (s == "euroc") return DatasetKind::kEuroc;
  if (s == "kitti") return DatasetKind::kKitti;
  if (s == "vkitti2") return DatasetKind::kVkitti2;
  if (s == "images") return DatasetKind::kImageFolder;
  throw InvalidArgument("dataset kind '" + s +
                        "': expected tartanair, pointodyssey, tum, euroc, kitti, vkitti2 or images");
}

std::string DatasetKindName(DatasetKind k) {
  switch (k) {
    case DatasetKind::kTartanAir: return "tartanair";
    case DatasetKind::kPointOdyssey: return "pointodyssey";
    case DatasetKind::kTum: return "tum";
    case DatasetKind::kEuroc: return "euroc";
    case DatasetKind::kKitti: return "kitti";
    case DatasetKind::kVkitti2: return "vkitti2";
    case DatasetKind::kImageFolder: return "images";
  }
  return "unknown";
}

Sequence ReadSequence(DatasetKind kind, const std::string& dir, const std::string& name) {
  switch (kind) {
    case DatasetKind::kTartanAir: return ReadTartanAir(dir, name);
    case DatasetKind::kPointOdyssey: return ReadPointOdyssey(dir, name);
    case DatasetKind::kTum: return ReadTum(dir, name);
    case DatasetKind::kEuroc: return ReadEuroc(dir, name);
    case DatasetKind::kKitti: return ReadKitti(dir, name);
    case DatasetKind::kVkitti2: return ReadVkitti2(dir, name);
    case DatasetKind::kImageFolder: return ReadImageFolder(dir, name);
  }
  throw InvalidArgument("ReadSequence: unknown dataset kind");
}

namespace {

// Whether folder p is a sequence of `kind` (the files its reader opens first).
bool IsSequenceDir(DatasetKind kind, const fs::path& p) {
  switch (kind) {
    case DatasetKind::kTartanAir: return IsDir((p / "image_left").string());
    case DatasetKind::kPointOdyssey: return IsDir((p / "rgbs").string());
    case DatasetKind::kImageFolder: return ListImages(p.string()).size() >= 2;
    case DatasetKind::kTum: return IsFile((p / "rgb.txt").string());
    case DatasetKind::kEuroc:
      return IsFile((p / "mav0/cam0/data.csv").string()) ||
             (p.filename() != "mav0" && IsFile((p / "cam0/data.csv").string()) && IsFile((p / "cam1/data.csv").string()));
    case DatasetKind::kKitti:
      return IsFile((p / "calib.txt").string()) && (IsDir((p / "image_0").string()) || IsDir((p / "image_2").string()));
    case DatasetKind::kVkitti2: return IsFile((p / "intrinsic.txt").string()) && IsDir((p / "frames").string());
  }
  return false;
}

bool IsRealKind(DatasetKind k) {
  return k != DatasetKind::kTartanAir && k != DatasetKind::kPointOdyssey && k != DatasetKind::kImageFolder;
}

// What FindSequences looked for, for its error message ("" for the real datasets).
std::string LookedFor(DatasetKind kind) {
  switch (kind) {
    case DatasetKind::kTartanAir: return " (looked for image_left/ folders)";
    case DatasetKind::kPointOdyssey: return " (looked for rgbs/ folders)";
    case DatasetKind::kImageFolder: return " (looked for folders with >= 2 *.jpg / *.png images)";
    default: return "";
  }
}

}  // namespace

std::vector<SequenceDir> FindSequences(DatasetKind kind, const std::string& root_in) {
  const bool real = IsRealKind(kind);
  const fs::path root = real ? fs::path(Normal(root_in)) : fs::path(root_in).lexically_normal();
  if (!IsDir(root.string())) throw IoError(root.string(), "no such directory");
  if (IsSequenceDir(kind, root)) {
    // VKITTI2's sequences are <scene>/<variation>: both in the name.
    const std::string name = kind == DatasetKind::kVkitti2
                                 ? root.parent_path().filename().string() + "_" + root.filename().string()
                                 : DefaultName(root.string());
    return {{root.string(), name}};
  }
  std::vector<SequenceDir> out;
  WalkDirs(root.string(), real ? 6 : 5, [&](const std::string& dir, int) {
    const fs::path p(dir);
    if (!IsSequenceDir(kind, p)) return true;
    std::string rel = real ? fs::relative(p, root).string() : p.lexically_relative(root).string();
    std::replace(rel.begin(), rel.end(), '/', '_');
    out.push_back({p.string(), rel});
    return false;
  });
  std::sort(out.begin(), out.end(), [](const SequenceDir& a, const SequenceDir& b) { return a.name < b.name; });
  if (out.empty()) throw IoError(root.string(), "holds no " + DatasetKindName(kind) + " sequence" + LookedFor(kind));
  return out;
}

FoundSequences FindSequencesOfAnyKind(const std::string& root, const std::string& kind) {
  std::vector<DatasetKind> kinds{DatasetKind::kTartanAir, DatasetKind::kPointOdyssey, DatasetKind::kTum,
                                 DatasetKind::kEuroc,     DatasetKind::kKitti,        DatasetKind::kVkitti2};
  if (kind != "auto") kinds = {ParseDatasetKind(kind)};
  std::string tried;
  for (DatasetKind k : kinds) {
    try {
      FoundSequences f{k, FindSequences(k, root)};
      if (!f.dirs.empty()) return f;
    } catch (const IoError& e) {
      tried += " [" + DatasetKindName(k) + ": " + e.what() + "]";
    }
  }
  const std::string what = kind == "auto" ? std::string("a layout d3flow reads") : kind;
  throw IoError(root, "no sequence folder of " + what + tried);
}

}  // namespace data
}  // namespace d3flow
