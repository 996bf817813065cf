// Sequence: one video of a dataset in our conventions (OpenCV axes, T_cw poses), frames decoded lazily.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "dataloader/image.h"
#include "core/geometry/pose.h"

namespace d3flow {
namespace data {

// Pinhole intrinsics in pixels of the image they belong to.
struct Intrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

// A sequence of frames with optional ground truth. Loaders are called on demand (lazy decode) and throw
// d3flow::IoError / InvalidArgument naming the file and the reason; they are safe to call from several threads
// at once (each call reads its own file).
struct Sequence {
  std::string name;         // unique within a dataset folder, e.g. "abandonedfactory_Easy_P000"
  std::string source_path;  // folder it was read from
  int num_frames = 0;
  int width = 0, height = 0;            // of the left images
  std::vector<Intrinsics> intrinsics;   // [num_frames] (per-frame allowed; equal entries for fixed cameras)
  std::vector<double> timestamps;       // [num_frames] seconds
  double baseline = 0;                  // metres, right camera = left camera shifted +baseline along x; 0 = mono

  // Frames: RGB u8 [H,W,3]. load_right is empty for monocular data.
  std::function<ImageU8(int)> load_left;
  std::function<ImageU8(int)> load_right;

  // Ground truth (each may be absent). Poses T_cw (world -> camera, OpenCV axes), tx ty tz qx qy qz qw.
  std::vector<geo::Pose7> gt_poses;
  std::function<ImageF32(int)> load_depth;         // f32 [H,W,1] z-depth in metres, 0 = invalid
  std::function<ImageF32(int)> load_flow;          // f32 [H,W,2] forward flow t -> t+1 in px, t < num_frames-1
  std::function<ImageU8(int)> load_dynamic_mask;   // u8 [H,W,1] 1 = static, 0 = dynamic (paper's M_d)
  std::function<ImageU8(int)> load_object_mask;    // u8 [H,W,1] instance id, 0 = background (no object)

  bool has_right() const { return static_cast<bool>(load_right); }
  bool has_gt_poses() const { return !gt_poses.empty(); }
  bool has_depth() const { return static_cast<bool>(load_depth); }
  bool has_flow() const { return static_cast<bool>(load_flow); }
  bool has_dynamic_mask() const { return static_cast<bool>(load_dynamic_mask); }
  bool has_object_mask() const { return static_cast<bool>(load_object_mask); }

  // Range-checked accessors (InvalidArgument on a bad index or a missing stream).
  ImageU8 Left(int i) const;
  ImageU8 Right(int i) const;
  ImageF32 Depth(int i) const;
  ImageF32 Flow(int i) const;
  ImageU8 DynamicMask(int i) const;
  ImageU8 ObjectMask(int i) const;
  // Checks sizes of intrinsics/timestamps/poses against num_frames; InvalidArgument naming the field.
  void Validate() const;
};

}  // namespace data
}  // namespace d3flow
