// A classical feature-based visual odometry baseline (OpenCV; built only with D3FLOW_WITH_OPENCV) so every
// benchmark table has a comparison row: ORB features matched against the last keyframe (ratio test), the
// essential matrix (RANSAC) + recoverPose to bootstrap a monocular map, then PnP (RANSAC) on the keyframe's 3-D
// points; new keyframes triangulate their matches (mono) or take metric 3-D points from the right image
// (stereo, row-aligned ORB matches) or the depth image (RGB-D). Lost frames keep the last pose.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/slam/options.h"
#include "core/slam/slam.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace eval {

struct BaselineVoOptions {
  slam::Mode mode = slam::Mode::kMono;
  int num_features = 1500;
  double ratio = 0.8;            // Lowe's ratio test
  double keyframe_parallax = 0.025;  // median displacement (fraction of the image width) for a new keyframe
  double ransac_px = 1.5;
  int min_inliers = 12;
  // Throws InvalidArgument naming the field.
  void Validate() const;
};

struct BaselineVoResult {
  std::vector<int64_t> frame_index;
  std::vector<double> timestamps;
  std::vector<geo::Pose7> poses_cw;  // T_cw
  int64_t keyframes = 0, lost_frames = 0;
  double seconds = 0;
};

// Frames `ids` of seq (all when empty). Throws InvalidArgument (stereo without right images, rgbd without depth,
// empty sequence), IoError for unreadable frames.
BaselineVoResult RunBaselineVo(const data::Sequence& seq, const BaselineVoOptions& options,
                               std::vector<int64_t> ids = {});

}  // namespace eval
}  // namespace d3flow
