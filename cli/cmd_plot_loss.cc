// `d3flow plot-loss run.csv[:label] ... --out loss.png`: the training-loss curves of `d3flow train --loss-log`
// files (columns: step, total loss, the loss terms, lr, skipped) in one PNG: one panel with axes per column (the
// total, every loss term, the learning rate), each log a line, raw (faint) and as a moving average
// (evaluator/loss_plot.h).
// d3flow-cli-requires: d3flow_chart
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "common/error.h"
#include "evaluator/loss_plot.h"

namespace d3flow {
namespace cli {
namespace {

struct PlotLossArgs {
  std::vector<std::string> inputs;
  std::string out;
  chart::LossPlotOptions plot;
};

int RunPlotLoss(const PlotLossArgs& a) {
  std::vector<chart::LossLog> logs;
  for (const auto& in : a.inputs) logs.push_back(chart::ReadLossLog(in));
  chart::PlotLossLogs(a.out, logs, a.plot);
  const size_t c = a.plot.column > 0 ? size_t(a.plot.column - 1) : 0;  // the summary is of the plotted/total column
  for (const auto& l : logs) {
    const std::vector<double>& y = l.values[std::min(c, l.values.size() - 1)];
    const size_t k = std::min<size_t>(20, y.size());
    double first = 0, last = 0;
    for (size_t i = 0; i < k; ++i) first += y[i] / double(k);
    for (size_t i = y.size() - k; i < y.size(); ++i) last += y[i] / double(k);
    std::printf("%s: %zu steps, mean of the first %zu %.3f, of the last %zu %.3f\n", l.label.c_str(), y.size(), k,
                first, k, last);
  }
  std::printf("plot-loss: -> %s\n", a.out.c_str());
  return 0;
}

Registrar reg{"plot-loss", [](CLI::App& app, CommandFn* fn) {
                auto* a = new PlotLossArgs();  // lives for the process (CLI11 binds to it)
                auto* sub = app.add_subcommand("plot-loss", "Plot `d3flow train --loss-log` CSVs into a PNG");
                sub->add_option("logs", a->inputs, "loss.csv or loss.csv:label (repeatable)")->required();
                sub->add_option("--out", a->out, "PNG to write")->required();
                sub->add_option("--title", a->plot.title, "Title")->capture_default_str();
                sub->add_option("--column", a->plot.column,
                                "Only this CSV column (1 = total loss); default: the total, every term and lr")
                    ->check(CLI::Range(1, 64));
                sub->add_option("--smooth", a->plot.smooth, "Moving-average window in steps (1 = raw only)")
                    ->check(CLI::Range(1, 100000))
                    ->capture_default_str();
                sub->add_flag("--log-y", a->plot.log_y, "Logarithmic loss axes");
                sub->callback([fn, a] { *fn = [a] { return RunPlotLoss(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
