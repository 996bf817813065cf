// Dense point cloud of a SLAM run as PLY (binary little-endian, float xyz + uchar rgb), in the SLAM's world frame
// (the first keyframe's camera; mono: the SLAM's scale), from the keyframes' 1/8-resolution inverse depths.
#pragma once

#include <cstdint>
#include <string>

#include "core/slam/slam.h"

namespace d3flow {
namespace eval {

struct PointCloudOptions {
  double min_disp = 0.02;      // skip points farther than 1 / min_disp
  bool static_only = true;     // skip pixels with M_d < 0.5 (dynamic)
};

// Returns the number of points written. Throws IoError when the file cannot be written.
int64_t WritePointCloudPly(const std::string& path, const slam::SlamResult& r, const PointCloudOptions& o = {});

}  // namespace eval
}  // namespace d3flow
