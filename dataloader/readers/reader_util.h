// Helpers shared by the dataset readers (dataloader/readers/*.cc): decoding, text parsing, undistortion maps,
// ground-truth lookup. Internal to d3flow_dataloader (readers.h is the interface).
#pragma once

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
#include <opencv2/core.hpp>
#endif

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "dataloader/image_io.h"
#include "dataloader/readers.h"
#include "dataloader/rectify.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace data {
namespace reader_util {

// ---- files and names
// The folder's name ("seq" when it has none).
std::string DefaultName(const std::string& dir);
// lexically_normal without trailing '/'.
std::string Normal(const std::string& dir);
// "path:line: ".
std::string Where(const std::string& path, int line);
// Empty, whitespace-only or '#' comment line.
bool Blank(const std::string& l);
// Columns of a whitespace (or comma) separated line.
std::vector<std::string> Split(const std::string& l, bool comma);
// s as a number, InvalidArgument "<where>'s' is not a number" otherwise.
double ToDouble(const std::string& s, const std::string& where);
// key=value lines of a file (empty when the file does not exist).
std::map<std::string, std::string> ReadKeyValues(const std::string& path);
// Files in `dir` whose name ends with `suffix`.
size_t CountFiles(const std::string& dir, const std::string& suffix);
// *.jpg / *.jpeg / *.png directly in `dir`, sorted by name.
std::vector<std::string> ListImages(const std::string& dir);

// ---- images
ImageU8 DecodeRgb(const std::string& path, int want_w, int want_h);
DecodedImage DecodeRaw(const std::string& path, int want_w, int want_h);
// A mask PNG drawn in any colour -> u8 [H,W,1]: dynamic_visible: 255 = dynamic -> 0 (M_d), else the raw value.
ImageU8 MaskFromPng(const std::string& path, int w, int h, bool dynamic_visible);
// A float32 npy of shape (H, W) or (H, W, C) (float16 too when allow_half).
ImageF32 NpyImage(const std::string& path, int w, int h, int c, bool allow_half);
// Any 8/16-bit grey or colour image -> RGB u8 (16-bit scaled down by 256, rounded, as cv::Mat::convertTo).
ImageU8 ToRgb(const DecodedImage& m, const std::string& path);
enum ImreadFlag { kImreadColor, kImreadUnchanged };
DecodedImage Imread(const std::string& path, ImreadFlag flags, int want_w, int want_h);
// uint16 depth PNG -> metres (v * scale), `invalid` raw value -> 0.
ImageF32 DepthU16(const DecodedImage& m, const std::string& path, double scale, int invalid);

// ---- undistortion (OpenCV's maps and remap, or dataloader/rectify.h without OpenCV)
#ifdef D3FLOW_DATALOADER_HAS_OPENCV
cv::Mat ToCvK(const Intrinsics& K);
struct RemapMaps {
  cv::Mat map1, map2;
};
#else
// Without OpenCV (the GPU machine's build): dataloader/rectify.h, OpenCV's maps and remaps step for step.
using RemapMaps = RemapTable;
#endif
ImageU8 RemapRgb(const ImageU8& in, const RemapMaps& m);
ImageF32 RemapDepthNearest(const ImageF32& in, const RemapMaps& m);
// Undistortion maps (no rectification, new camera = K) as cv::initUndistortRectifyMap.
std::shared_ptr<RemapMaps> UndistortMaps(const Intrinsics& K, const std::array<double, 5>& dist, int W, int H);

// ---- poses and ground truth
// Row-major 4x4 -> rigid transform, rotation re-orthonormalised (files carry ~1e-9 rounding).
Eigen::Isometry3d FromRowMajor16(const std::array<double, 16>& a);
// Nearest index of `t` in sorted `ts` within max_dt, or -1.
int Nearest(const std::vector<double>& ts, double t, double max_dt);
// Pose at t by interpolation between bracketing samples (at most max_gap apart, or within max_gap of one sample).
bool PoseAt(const std::vector<double>& ts, const std::vector<Eigen::Isometry3d>& T, double t, double max_gap,
            Eigen::Isometry3d* out);
// Frames without ground truth: trim them (and the per-frame file lists a, b, c) or clear s.gt_poses.
void TrimOrClear(Sequence& s, std::vector<bool>& has_gt, bool trim, std::vector<std::string>* a,
                 std::vector<std::string>* b, std::vector<std::string>* c);

}  // namespace reader_util
}  // namespace data
}  // namespace d3flow
