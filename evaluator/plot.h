// Pictures of a SLAM run (built only with D3FLOW_WITH_OPENCV; drawn with axes by evaluator/chart.h): the estimated
// trajectory against the ground truth (top view x-z and x/y/z against time, both camera -> world, estimate already
// aligned), and per-keyframe figures of the dynamic mask, inverse depth and the induced flow to the next keyframe.
#pragma once

#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "core/slam/slam.h"
#include "evaluator/trajectory.h"

namespace d3flow {
namespace eval {

// A figure (1300x700) of the estimate against the ground truth: the top view (x right against z forward, equal
// scale on both axes) and x / y / z against time (seconds since the first pose; the frame index for trajectories
// without timestamps), with axes, ticks, units (`unit`: "m", or the SLAM's own unit for unaligned monocular
// estimates), a legend and the title (never cut: shrunk or wrapped). gt may be empty (estimate only). Throws
// InvalidArgument for an empty estimate, IoError when the PNG cannot be written.
void PlotTrajectories(const std::string& path, const Trajectory& gt, const Trajectory& est, const std::string& title,
                      const std::string& unit = "m");

// Flow [h, w, 2] (pixels of the map) as a picture in axes (x / y in pixels, times `pixel_size` -- 8 for the 1/8
// resolution maps, so the axes count pixels of the working image) with a colour-wheel legend (hue = direction,
// saturation = magnitude, scaled by the largest magnitude, printed in pixels x pixel_size); shown at x`scale`.
void WriteFlowPng(const std::string& path, const at::Tensor& flow, int scale = 8, const std::string& title = "flow",
                  double pixel_size = 1.0);
// Values [h, w] in [lo, hi] (mask: lo 0, hi 1) as a viridis picture in axes with a colour bar labelled
// `value_label` (with its unit); axes as WriteFlowPng.
void WriteScalarPng(const std::string& path, const at::Tensor& values, double lo, double hi, int scale = 8,
                    const std::string& title = "", const std::string& value_label = "value", double pixel_size = 1.0);

// For up to `max_keyframes` keyframes of r: <dir>/kf_<frame>_{mask,disp,flow}.png (the dynamic mask M_d, the
// inverse depth in 1/`length_unit`, the induced static flow to the next keyframe). Returns the files written.
int WriteKeyframeVisuals(const std::string& dir, const slam::SlamResult& r, int max_keyframes = 8,
                         const std::string& length_unit = "unit");

}  // namespace eval
}  // namespace d3flow
