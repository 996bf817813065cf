// A top-down (x-z plane, OpenCV axes: y points down) PNG plot of an estimated trajectory and its ground truth,
// drawn with OpenCV for `d3flow submit --plot`.
#pragma once

#include <string>

#include "evaluator/trajectory.h"

namespace d3flow {
namespace server {

// est (aligned to gt's frame) in blue, gt (may be null) in green, start marked. Throws IoError when unwritable.
void WriteTrajectoryPlot(const std::string& path, const eval::Trajectory& est, const eval::Trajectory* gt,
                         const std::string& title);

}  // namespace server
}  // namespace d3flow
