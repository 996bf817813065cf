// `d3flow plot-loss run.csv[:label] ... --out loss.png`: the training-loss curves of `d3flow train --loss-log`
// files (columns: step, total loss, the loss terms, lr, skipped) in one PNG, raw and as a moving average.
// d3flow-cli-requires: d3flow_evaluator_slam
#include <CLI/CLI.hpp>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "common/error.h"
#include "evaluator/plot.h"

namespace d3flow {
namespace cli {
namespace {

struct PlotLossArgs {
  std::vector<std::string> inputs;
  std::string out, title = "training loss";
  int column = 1, smooth = 15;
};

eval::Series ReadLossCsv(const std::string& spec, int column) {
  std::string path = spec, label;
  const auto colon = spec.rfind(':');
  if (colon != std::string::npos && colon + 1 < spec.size()) {
    path = spec.substr(0, colon);
    label = spec.substr(colon + 1);
  }
  std::ifstream in(path);
  if (!in) throw IoError(path, "cannot open the loss log");
  eval::Series s;
  s.name = label.empty() ? path : label;
  std::string line;
  int64_t n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) f.push_back(c);
    if (int(f.size()) <= column) {
      throw InvalidArgument(path + ":" + std::to_string(n) + ": " + std::to_string(f.size()) +
                            " columns, --column " + std::to_string(column) + " asked");
    }
    try {
      s.x.push_back(std::stod(f[0]));
      s.y.push_back(std::stod(f[size_t(column)]));
    } catch (const std::logic_error&) {
      throw InvalidArgument(path + ":" + std::to_string(n) + ": not a number in '" + line + "'");
    }
  }
  if (s.x.empty()) throw InvalidArgument(path + ": no rows");
  return s;
}

int RunPlotLoss(const PlotLossArgs& a) {
#ifdef D3FLOW_EVALUATOR_HAS_OPENCV
  std::vector<eval::Series> series;
  for (const auto& in : a.inputs) series.push_back(ReadLossCsv(in, a.column));
  eval::PlotSeries(a.out, series, a.title, "step", a.column == 1 ? "total loss" : "column " + std::to_string(a.column),
                   a.smooth);
  for (const auto& s : series) {
    const size_t k = std::min<size_t>(20, s.y.size());
    double first = 0, last = 0;
    for (size_t i = 0; i < k; ++i) first += s.y[i] / double(k);
    for (size_t i = s.y.size() - k; i < s.y.size(); ++i) last += s.y[i] / double(k);
    std::printf("%s: %zu steps, mean of the first %zu %.3f, of the last %zu %.3f\n", s.name.c_str(), s.y.size(), k,
                first, k, last);
  }
  std::printf("plot-loss: -> %s\n", a.out.c_str());
  return 0;
#else
  (void)a;
  throw InvalidArgument("plot-loss needs the OpenCV build (D3FLOW_WITH_OPENCV)");
#endif
}

Registrar reg{"plot-loss", [](CLI::App& app, CommandFn* fn) {
                auto* a = new PlotLossArgs();  // lives for the process (CLI11 binds to it)
                auto* sub = app.add_subcommand("plot-loss", "Plot `d3flow train --loss-log` CSVs into a PNG");
                sub->add_option("logs", a->inputs, "loss.csv or loss.csv:label (repeatable)")->required();
                sub->add_option("--out", a->out, "PNG to write")->required();
                sub->add_option("--title", a->title, "Title");
                sub->add_option("--column", a->column, "CSV column to plot (1 = total loss)")->check(CLI::Range(1, 64));
                sub->add_option("--smooth", a->smooth, "Moving-average window in steps (1 = raw only)")
                    ->check(CLI::Range(1, 100000));
                sub->callback([fn, a] { *fn = [a] { return RunPlotLoss(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
