// Loss curves of `d3flow train --loss-log` files for `d3flow plot-loss` (torch-free; OpenCV builds, d3flow_chart).
//
// A loss log has one line per step: step, total, <terms>, lr, skipped (no header; the terms in the alphabetical
// order of the loss's term names). The names are known from the term count: 4 -> the self-supervised objective
// (art_mask, flow, geo, prior_mask), 5 -> with the optional dyn_l1, 3 -> DROID's supervised baseline (flow, pose,
// residual); other counts get "term 1..n". A first line that is not numeric is read as a header naming the columns
// (so logs with a header work too). Terms are logged unweighted (the total is the weighted sum).
#pragma once

#include <string>
#include <vector>

#include "evaluator/chart.h"

namespace d3flow {
namespace chart {

struct LossLog {
  std::string path, label;            // label: from "path:label", else the path
  std::vector<std::string> columns;   // names of columns 1.. (total, terms..., lr, skipped)
  std::vector<double> steps;
  std::vector<std::vector<double>> values;  // values[c][row] for columns[c]
};

// spec: "loss.csv" or "loss.csv:label". Throws IoError (cannot open) or InvalidArgument naming "file:line" (a
// non-number, rows of different widths, fewer than 2 columns, no rows).
LossLog ReadLossLog(const std::string& spec);

struct LossPlotOptions {
  std::string title = "training loss";
  int smooth = 15;         // centred moving average over this many steps (1 = raw only); raw curves stay faint
  bool log_y = false;
  int column = 0;          // > 0: only this CSV column (1 = total), one panel; 0 = total, every term and lr
};

struct LossFigure {
  std::vector<std::string> columns;  // the plotted columns, one panel each, in order
  std::vector<AxesLayout> panels;
  int width = 0, height = 0;         // of the PNG
};

// One panel per plotted column (a grid, up to 3 across), every log a line in each panel with a legend. Throws
// InvalidArgument (no logs, --column beyond a log's columns, logs of different layouts), IoError (PNG).
LossFigure PlotLossLogs(const std::string& path, const std::vector<LossLog>& logs, const LossPlotOptions& options);

}  // namespace chart
}  // namespace d3flow
