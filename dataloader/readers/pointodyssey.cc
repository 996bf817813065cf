// PointOdyssey reader: anno.npz intrinsics / extrinsics, 16-bit depth, masks (readers.h).
#include "dataloader/readers.h"

#include <filesystem>

#include <Eigen/SVD>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/npy.h"
#include "dataloader/readers/reader_util.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;
using namespace reader_util;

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
    s.gt_poses.push_back(geo::PoseToVec7(T));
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

}  // namespace data
}  // namespace d3flow
