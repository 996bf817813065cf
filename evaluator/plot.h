// Pictures of a SLAM run (OpenCV drawing; built only with D3FLOW_WITH_OPENCV): the estimated trajectory against
// the ground truth (top view x-z and x/y/z against time, both camera -> world, estimate already aligned), and
// per-keyframe visualisations of the dynamic mask, inverse depth and the induced flow to the next keyframe.
#pragma once

#include <string>
#include <vector>

#include "core/slam/slam.h"
#include "evaluator/trajectory.h"

namespace d3flow {
namespace eval {

// Writes a PNG (about 1200x600). gt may be empty (estimate only). Throws IoError when it cannot be written.
void PlotTrajectories(const std::string& path, const Trajectory& gt, const Trajectory& est, const std::string& title);

// A line chart of named series (x, y) with a legend, axis ranges and, when `smooth` > 1, each series also drawn as
// its centred moving average over `smooth` points (raw series faint). Used for training-loss curves. Throws
// InvalidArgument for no series / an empty series, IoError when the PNG cannot be written.
struct Series {
  std::string name;
  std::vector<double> x, y;
};
void PlotSeries(const std::string& path, const std::vector<Series>& series, const std::string& title,
                const std::string& x_label, const std::string& y_label, int smooth = 1);

// Flow [h, w, 2] (any unit) as the Middlebury colour wheel, scaled by its maximum magnitude, upscaled x`scale`.
void WriteFlowPng(const std::string& path, const at::Tensor& flow, int scale = 8);
// Values [h, w] in [lo, hi] as a colour map (mask: lo 0, hi 1), upscaled x`scale`.
void WriteScalarPng(const std::string& path, const at::Tensor& values, double lo, double hi, int scale = 8);

// For up to `max_keyframes` keyframes of r: <dir>/kf_<frame>_{mask,disp,flow}.png. Returns the files written.
int WriteKeyframeVisuals(const std::string& dir, const slam::SlamResult& r, int max_keyframes = 8);

}  // namespace eval
}  // namespace d3flow
