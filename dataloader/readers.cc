// TartanAir and PointOdyssey readers (decode through dataloader/image_io.h), conversion to OpenCV axes and T_cw.
#include "dataloader/readers.h"

#include "dataloader/real/real_readers.h"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <map>
#include <sstream>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/image_io.h"
#include "dataloader/npy.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;

namespace {

ImageU8 DecodeRgb(const std::string& path, int want_w, int want_h) { return ReadRgbFile(path, want_w, want_h); }

DecodedImage DecodeRaw(const std::string& path, int want_w, int want_h) {
  return ReadImageFile(path, ImageRead::kUnchanged, want_w, want_h);
}

ImageU8 MaskFromPng(const std::string& path, int w, int h, bool dynamic_visible) {
  const DecodedImage m = DecodeRaw(path, w, h);
  ImageU8 out(w, h, 1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      int any = 0;  // the largest channel (a mask drawn in any colour), saturated to 8 bit
      for (int c = 0; c < m.channels; ++c) any = std::max(any, m.at(y, x, c));
      const uint8_t v = uint8_t(std::min(any, 255));
      out.at(y, x) = dynamic_visible ? (v >= 128 ? 0 : 1) : v;  // dynamic png: 255 = dynamic -> M_d = 0
    }
  return out;
}

// A float32 npy of shape (H, W) or (H, W, C).
ImageF32 NpyImage(const std::string& path, int w, int h, int c, bool allow_half) {
  const NpyArray a = ReadNpy(path);
  if (!(a.dtype == "<f4" || (allow_half && a.dtype == "<f2")))
    throw InvalidArgument(path + ": dtype " + a.dtype + ", expected <f4 (float32)");
  const bool ok = (c == 1 && a.shape.size() == 2 && a.shape[0] == h && a.shape[1] == w) ||
                  (a.shape.size() == 3 && a.shape[0] == h && a.shape[1] == w && a.shape[2] == c);
  if (!ok)
    throw InvalidArgument(path + ": shape " + a.ShapeString() + ", expected (" + std::to_string(h) + ", " +
                          std::to_string(w) + (c > 1 ? ", " + std::to_string(c) : "") + ")");
  ImageF32 out(w, h, c);
  out.data = a.ToFloat(path);
  return out;
}

ImageU8 NpyMask(const std::string& path, int w, int h) {
  const NpyArray a = ReadNpy(path);
  if (a.shape.size() != 2 || a.shape[0] != h || a.shape[1] != w)
    throw InvalidArgument(path + ": shape " + a.ShapeString() + ", expected (" + std::to_string(h) + ", " +
                          std::to_string(w) + ")");
  const auto v = a.ToDouble(path);
  ImageU8 out(w, h, 1);
  for (size_t i = 0; i < v.size(); ++i) out.data[i] = uint8_t(std::clamp(v[i], 0.0, 255.0));
  return out;
}

std::map<std::string, std::string> ReadKeyValues(const std::string& path) {
  std::map<std::string, std::string> kv;
  if (!IsFile(path)) return kv;
  for (const auto& l : ReadLines(path)) {
    auto e = l.find('=');
    if (e != std::string::npos) kv[l.substr(0, e)] = l.substr(e + 1);
  }
  return kv;
}

size_t CountFiles(const std::string& dir, const std::string& suffix) {
  size_t n = 0;
  for (const DirEntry& e : ListDir(dir)) {
    const std::string& f = e.name;
    if (f.size() >= suffix.size() && f.compare(f.size() - suffix.size(), suffix.size(), suffix) == 0) ++n;
  }
  return n;
}

std::string DefaultName(const std::string& dir) {
  std::string n = fs::path(dir).lexically_normal().filename().string();
  if (n.empty()) n = fs::path(dir).lexically_normal().parent_path().filename().string();
  return n.empty() ? "seq" : n;
}

}  // namespace

Sequence ReadTartanAir(const std::string& dir_in, const std::string& name) {
  const std::string dir = fs::path(dir_in).lexically_normal().string();
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string d = dir + "/";
  if (!IsDir(d + "image_left")) throw IoError(d + "image_left", "missing (not a TartanAir sequence folder)");
  const std::string pose_path = d + "pose_left.txt";
  if (!IsFile(pose_path)) throw IoError(pose_path, "missing pose file");
  Sequence s;
  s.name = name.empty() ? DefaultName(dir) : name;
  s.source_path = dir;
  const Eigen::Matrix3d P = NedToCv();
  int lineno = 0;
  for (const auto& l : ReadLines(pose_path)) {
    ++lineno;
    if (l.find_first_not_of(" \t") == std::string::npos) continue;
    std::istringstream in(l);
    Pose7 v;
    for (auto& x : v)
      if (!(in >> x))
        throw InvalidArgument(pose_path + ":" + std::to_string(lineno) + ": expected 7 numbers tx ty tz qx qy qz qw");
    const Eigen::Isometry3d T_wc_ned = PoseFromVec7(v);
    Eigen::Isometry3d T_wc = Eigen::Isometry3d::Identity();
    T_wc.linear() = P * T_wc_ned.linear() * P.transpose();
    T_wc.translation() = P * T_wc_ned.translation();
    s.gt_poses.push_back(PoseToVec7(T_wc.inverse()));
  }
  s.num_frames = int(s.gt_poses.size());
  if (s.num_frames == 0) throw InvalidArgument(pose_path + ": no poses");
  for (int i = 0; i < s.num_frames; ++i) {
    const std::string p = d + Fmt("image_left/%06d_left.png", i);
    if (!IsFile(p)) throw IoError(p, "missing image (" + pose_path + " has " + std::to_string(s.num_frames) + " poses)");
  }
  const size_t nimg = CountFiles(d + "image_left", "_left.png");
  if (nimg != size_t(s.num_frames))
    throw InvalidArgument(pose_path + ": " + std::to_string(s.num_frames) + " poses but " + std::to_string(nimg) +
                          " images in " + d + "image_left (one pose line per frame expected)");
  const ImageU8 first = DecodeRgb(d + "image_left/000000_left.png", 0, 0);
  const int W = first.width, H = first.height;
  s.width = W;
  s.height = H;
  s.intrinsics.assign(size_t(s.num_frames), Intrinsics{320.0 * W / 640.0, 320.0 * H / 480.0, W / 2.0, H / 2.0});
  for (int i = 0; i < s.num_frames; ++i) s.timestamps.push_back(i / 10.0);
  s.load_left = [d, W, H](int i) { return DecodeRgb(d + Fmt("image_left/%06d_left.png", i), W, H); };
  const auto meta = ReadKeyValues(d + "d3flow_synth.txt");
  // Our generator records its intrinsics (they differ from TartanAir's rule with `--focal-scale`).
  if (meta.count("fx") && meta.count("fy") && meta.count("cx") && meta.count("cy"))
    s.intrinsics.assign(size_t(s.num_frames), Intrinsics{std::stod(meta.at("fx")), std::stod(meta.at("fy")),
                                                         std::stod(meta.at("cx")), std::stod(meta.at("cy"))});
  if (IsDir(d + "image_right") && CountFiles(d + "image_right", "_right.png") == size_t(s.num_frames)) {
    s.baseline = meta.count("baseline") ? std::stod(meta.at("baseline")) : 0.25;
    s.load_right = [d, W, H](int i) { return DecodeRgb(d + Fmt("image_right/%06d_right.png", i), W, H); };
  }
  if (IsDir(d + "depth_left"))
    s.load_depth = [d, W, H](int i) { return NpyImage(d + Fmt("depth_left/%06d_left_depth.npy", i), W, H, 1, false); };
  if (IsDir(d + "flow"))
    s.load_flow = [d, W, H](int i) { return NpyImage(d + Fmt2("flow/%06d_%06d_flow.npy", i, i + 1), W, H, 2, true); };
  if (IsDir(d + "dynamic_left")) {
    s.load_dynamic_mask = [d, W, H](int i) {
      return MaskFromPng(d + Fmt("dynamic_left/%06d_left_dynamic.png", i), W, H, true);
    };
  } else {
    s.load_dynamic_mask = [W, H](int) { return ImageU8(W, H, 1, 1); };  // TartanAir is static
  }
  // seg_left of real TartanAir holds semantic ids with no background class: only our generator's is an object mask.
  if (!meta.empty() && IsDir(d + "seg_left"))
    s.load_object_mask = [d, W, H](int i) { return NpyMask(d + Fmt("seg_left/%06d_left_seg.npy", i), W, H); };
  s.Validate();
  return s;
}

Sequence ReadPointOdyssey(const std::string& dir_in, const std::string& name) {
  const std::string dir = fs::path(dir_in).lexically_normal().string();
  if (!IsDir(dir)) throw IoError(dir, "no such directory");
  const std::string d = dir + "/";
  if (!IsDir(d + "rgbs")) throw IoError(d + "rgbs", "missing (not a PointOdyssey sequence folder)");
  std::string anno = d + "anno.npz";
  if (!IsFile(anno) && IsFile(d + "annotations.npz")) anno = d + "annotations.npz";
  if (!IsFile(anno)) throw IoError(anno, "missing annotation file");
  const auto npz = ReadNpz(anno);
  if (!npz.count("intrinsics")) throw InvalidArgument(anno + ": no 'intrinsics' array");
  if (!npz.count("extrinsics")) throw InvalidArgument(anno + ": no 'extrinsics' array");
  const NpyArray& Ka = npz.at("intrinsics");
  const NpyArray& Ea = npz.at("extrinsics");
  if (Ka.shape.size() != 3 || Ka.shape[1] != 3 || Ka.shape[2] != 3)
    throw InvalidArgument(anno + ": intrinsics shape " + Ka.ShapeString() + ", expected (T, 3, 3)");
  if (Ea.shape.size() != 3 || Ea.shape[1] != 4 || Ea.shape[2] != 4 || Ea.shape[0] != Ka.shape[0])
    throw InvalidArgument(anno + ": extrinsics shape " + Ea.ShapeString() + ", expected (" +
                          std::to_string(Ka.shape[0]) + ", 4, 4)");
  const auto K = Ka.ToDouble(anno + ":intrinsics");
  const auto E = Ea.ToDouble(anno + ":extrinsics");
  Sequence s;
  s.name = name.empty() ? DefaultName(dir) : name;
  s.source_path = dir;
  s.num_frames = int(Ka.shape[0]);
  if (s.num_frames == 0) throw InvalidArgument(anno + ": zero frames");
  std::string ext = IsFile(d + "rgbs/rgb_00000.jpg") ? "jpg" : "png";
  for (int i = 0; i < s.num_frames; ++i) {
    const std::string p = d + Fmt(("rgbs/rgb_%05d." + ext).c_str(), i);
    if (!IsFile(p)) throw IoError(p, "missing image (" + anno + " has " + std::to_string(s.num_frames) + " frames)");
  }
  const size_t nimg = CountFiles(d + "rgbs", "." + ext);
  if (nimg != size_t(s.num_frames))
    throw InvalidArgument(anno + ": " + std::to_string(s.num_frames) + " frames but " + std::to_string(nimg) +
                          " images in " + d + "rgbs");
  for (int i = 0; i < s.num_frames; ++i) {
    const double* k = &K[size_t(i) * 9];
    s.intrinsics.push_back({k[0], k[4], k[2], k[5]});
    Eigen::Matrix4d M;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) M(r, c) = E[size_t(i) * 16 + size_t(r) * 4 + size_t(c)];
    Eigen::Isometry3d T;
    // Re-orthonormalise (float32 storage).
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(M.topLeftCorner<3, 3>(), Eigen::ComputeFullU | Eigen::ComputeFullV);
    T.linear() = svd.matrixU() * svd.matrixV().transpose();
    T.translation() = M.topRightCorner<3, 1>();
    T.makeAffine();
    s.gt_poses.push_back(PoseToVec7(T));
    s.timestamps.push_back(i / 30.0);
  }
  const ImageU8 first = DecodeRgb(d + "rgbs/rgb_00000." + ext, 0, 0);
  const int W = first.width, H = first.height;
  s.width = W;
  s.height = H;
  s.load_left = [d, W, H, ext](int i) { return DecodeRgb(d + Fmt(("rgbs/rgb_%05d." + ext).c_str(), i), W, H); };
  const auto meta = ReadKeyValues(d + "d3flow_synth.txt");
  if (IsDir(d + "rgbs_right") && CountFiles(d + "rgbs_right", "." + ext) == size_t(s.num_frames) &&
      meta.count("baseline")) {
    s.baseline = std::stod(meta.at("baseline"));
    s.load_right = [d, W, H, ext](int i) { return DecodeRgb(d + Fmt(("rgbs_right/rgb_%05d." + ext).c_str(), i), W, H); };
  }
  if (IsDir(d + "depths"))
    s.load_depth = [d, W, H](int i) {
      const std::string p = d + Fmt("depths/depth_%05d.png", i);
      const DecodedImage m = DecodeRaw(p, W, H);
      if (m.bit_depth != 16 || m.channels != 1) throw InvalidArgument(p + ": depth png must be 16-bit single channel");
      ImageF32 out(W, H, 1);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) out.at(y, x) = float(m.u16[size_t(y) * size_t(W) + size_t(x)] / 65535.0 * 1000.0);
      return out;
    };
  if (IsDir(d + "flows"))
    s.load_flow = [d, W, H](int i) { return NpyImage(d + Fmt("flows/flow_%05d.npy", i), W, H, 2, true); };
  if (IsDir(d + "dynamics"))
    s.load_dynamic_mask = [d, W, H](int i) { return MaskFromPng(d + Fmt("dynamics/dynamic_%05d.png", i), W, H, true); };
  if (IsDir(d + "masks"))
    s.load_object_mask = [d, W, H](int i) { return MaskFromPng(d + Fmt("masks/mask_%05d.png", i), W, H, false); };
  s.Validate();
  return s;
}

namespace {
std::vector<std::string> ListImages(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext == ".jpg" || ext == ".jpeg" || ext == ".png") out.push_back(e.path().filename().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}
}  // namespace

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

namespace {
bool IsReal(DatasetKind k) {
  return k != DatasetKind::kTartanAir && k != DatasetKind::kPointOdyssey && k != DatasetKind::kImageFolder;
}
RealDatasetKind ToReal(DatasetKind k) {
  switch (k) {
    case DatasetKind::kTum: return RealDatasetKind::kTum;
    case DatasetKind::kEuroc: return RealDatasetKind::kEuroc;
    case DatasetKind::kKitti: return RealDatasetKind::kKitti;
    default: return RealDatasetKind::kVkitti2;
  }
}
}  // namespace

Sequence ReadSequence(DatasetKind kind, const std::string& dir, const std::string& name) {
  if (IsReal(kind)) return ReadRealSequence(ToReal(kind), dir, name);
  if (kind == DatasetKind::kImageFolder) return ReadImageFolder(dir, name);
  return kind == DatasetKind::kTartanAir ? ReadTartanAir(dir, name) : ReadPointOdyssey(dir, name);
}

std::vector<SequenceDir> FindSequences(DatasetKind kind, const std::string& root_in) {
  if (IsReal(kind)) return FindRealSequences(ToReal(kind), root_in);
  const fs::path root = fs::path(root_in).lexically_normal();
  if (!IsDir(root.string())) throw IoError(root.string(), "no such directory");
  auto is_seq = [&](const fs::path& p) {
    if (kind == DatasetKind::kImageFolder) return ListImages(p.string()).size() >= 2;
    return kind == DatasetKind::kTartanAir ? IsDir((p / "image_left").string()) : IsDir((p / "rgbs").string());
  };
  std::vector<SequenceDir> out;
  if (is_seq(root)) return {{root.string(), DefaultName(root.string())}};
  WalkDirs(root.string(), 5, [&](const std::string& dir, int) {
    const fs::path p(dir);
    if (!is_seq(p)) return true;
    std::string rel = p.lexically_relative(root).string();
    std::replace(rel.begin(), rel.end(), '/', '_');
    out.push_back({p.string(), rel});
    return false;
  });
  std::sort(out.begin(), out.end(), [](const SequenceDir& a, const SequenceDir& b) { return a.name < b.name; });
  if (out.empty())
    throw IoError(root.string(), "holds no " + DatasetKindName(kind) + " sequence (looked for " +
                                     (kind == DatasetKind::kTartanAir     ? "image_left/ folders"
                                      : kind == DatasetKind::kImageFolder ? "folders with >= 2 *.jpg / *.png images"
                                                                          : "rgbs/ folders") +
                                     ")");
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
