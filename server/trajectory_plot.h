// A top-down (x-z plane, OpenCV axes: y points down) PNG plot of an estimated trajectory and its ground truth,
// drawn with axes by evaluator/chart.h for `d3flow submit --plot`.
#pragma once

#include <string>

#include "evaluator/trajectory.h"

namespace d3flow {
namespace server {

// est (aligned to gt's frame) and gt (may be null) with axes in `unit`, a legend, the start marked, the title
// fitted (never cut). Throws InvalidArgument for an empty estimate, IoError when unwritable.
void WriteTrajectoryPlot(const std::string& path, const eval::Trajectory& est, const eval::Trajectory* gt,
                         const std::string& title, const std::string& unit = "m");

}  // namespace server
}  // namespace d3flow
