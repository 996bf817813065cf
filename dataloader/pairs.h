// Training-pair selection (paper appendix, "Training Initialization"): for each frame, the frames of a window of
// N that (1) can be triangulated with it -- GFTT corners tracked by pyramidal LK (forward-backward checked),
// findEssentialMat (RANSAC) with enough inliers, recoverPose cheirality inliers and enough parallax -- and
// (2) whose mean sparse LK flow lies in [flow_lo, flow_hi] px. Each kept pair stores the epipolar relative pose
// T_j_from_i (recoverPose, unit translation), used to initialise clips that start with that pair.
#pragma once

#include <deque>
#include <memory>
#include <vector>

#include "dataloader/image.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace data {

struct PairSelectionOptions {
  int window = 8;                 // candidates j in (i, i + window]
  double flow_lo = 8.0;           // px, mean sparse LK flow bounds (at the image resolution given)
  double flow_hi = 75.0;
  int max_corners = 400;
  double corner_quality = 0.01;
  double corner_min_distance = 5.0;  // px
  int min_tracks = 30;            // LK tracks surviving the forward-backward check
  int min_inliers = 25;           // essential-matrix inliers that also pass cheirality
  double min_inlier_ratio = 0.5;  // inliers / tracks
  double min_parallax_deg = 0.5;  // median ray angle after removing the rotation
  double ransac_threshold_px = 1.0;
  double fb_max_error_px = 1.0;
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

struct PairCandidate {
  int i = 0, j = 0;          // i < j
  float mean_flow = 0;       // px
  int tracks = 0, inliers = 0;
  double parallax_deg = 0;
  geo::Pose7 T_j_from_i{};        // x_j = R x_i + t, |t| = 1
};

// Incremental selector: feed frames in order; each AddFrame returns the accepted pairs (j, new) with the
// previous `window` frames. Memory: window + 1 frames (grey pyramids + corners).
class PairSelector {
 public:
  explicit PairSelector(const PairSelectionOptions& options);
  ~PairSelector();
  // rgb: [H,W,3] u8 (or [H,W,1] grey); K: intrinsics of that frame. Returns pairs ending at this frame.
  std::vector<PairCandidate> AddFrame(const ImageU8& rgb, const Intrinsics& K);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace data
}  // namespace d3flow
