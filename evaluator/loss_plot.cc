// Loss-log reading and the loss-curve figure (see loss_plot.h).
#include "evaluator/loss_plot.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>

#include "common/error.h"
#include "evaluator/chart.h"

namespace d3flow {
namespace chart {
namespace {

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> f;
  std::stringstream ss(line);
  for (std::string c; std::getline(ss, c, ',');) {
    const size_t a = c.find_first_not_of(" \t\r"), b = c.find_last_not_of(" \t\r");
    f.push_back(a == std::string::npos ? "" : c.substr(a, b - a + 1));
  }
  return f;
}

bool ToNumber(const std::string& s, double* v) {
  if (s.empty()) return false;
  char* end = nullptr;
  *v = std::strtod(s.c_str(), &end);
  return end && *end == '\0';
}

std::vector<std::string> DefaultColumns(size_t n) {  // n = columns after the step
  std::vector<std::string> terms;
  const size_t t = n >= 3 ? n - 3 : 0;
  if (t == 4) terms = {"art_mask", "flow", "geo", "prior_mask"};
  else if (t == 5) terms = {"art_mask", "dyn_l1", "flow", "geo", "prior_mask"};
  else if (t == 3) terms = {"flow", "pose", "residual"};
  else
    for (size_t k = 0; k < t; ++k) terms.push_back("term " + std::to_string(k + 1));
  std::vector<std::string> c;
  if (n < 3) {  // not a trainer log: plain columns
    for (size_t k = 0; k < n; ++k) c.push_back(k == 0 ? "total" : "column " + std::to_string(k + 1));
    return c;
  }
  c.push_back("total");
  c.insert(c.end(), terms.begin(), terms.end());
  c.push_back("lr");
  c.push_back("skipped");
  return c;
}

std::vector<double> MovingAverage(const std::vector<double>& y, int window) {
  std::vector<double> m(y.size());
  const size_t h = size_t(window / 2);
  for (size_t k = 0; k < y.size(); ++k) {
    const size_t a = k >= h ? k - h : 0, b = std::min(y.size(), k + h + 1);
    double sum = 0;
    size_t n = 0;
    for (size_t j = a; j < b; ++j)
      if (std::isfinite(y[j])) {
        sum += y[j];
        ++n;
      }
    m[k] = n ? sum / double(n) : std::nan("");
  }
  return m;
}

}  // namespace

LossLog ReadLossLog(const std::string& spec) {
  LossLog log;
  log.path = spec;
  const auto colon = spec.rfind(':');
  if (colon != std::string::npos && colon + 1 < spec.size() && spec.find('/', colon) == std::string::npos) {
    log.path = spec.substr(0, colon);
    log.label = spec.substr(colon + 1);
  }
  if (log.label.empty()) log.label = log.path;
  std::ifstream in(log.path);
  if (!in) throw IoError(log.path, "cannot open the loss log");
  std::string line;
  int n = 0;
  size_t width = 0;
  while (std::getline(in, line)) {
    ++n;
    if (line.find_first_not_of(" \t\r") == std::string::npos || line[line.find_first_not_of(" \t")] == '#') continue;
    const std::vector<std::string> f = Split(line);
    std::vector<double> v(f.size());
    bool numeric = true;
    for (size_t k = 0; k < f.size(); ++k) numeric = numeric && ToNumber(f[k], &v[k]);
    if (!numeric) {
      if (width == 0 && log.columns.empty() && f.size() >= 2) {  // a header line
        log.columns.assign(f.begin() + 1, f.end());
        continue;
      }
      throw InvalidArgument(log.path + ":" + std::to_string(n) + ": not a number in '" + line + "'");
    }
    if (f.size() < 2)
      throw InvalidArgument(log.path + ":" + std::to_string(n) + ": " + std::to_string(f.size()) +
                            " column(s); a loss log has at least step,total");
    if (width == 0) {
      width = f.size();
      if (log.columns.empty()) log.columns = DefaultColumns(width - 1);
      if (log.columns.size() != width - 1)
        throw InvalidArgument(log.path + ":" + std::to_string(n) + ": " + std::to_string(width) +
                              " columns, the header names " + std::to_string(log.columns.size() + 1));
      log.values.assign(width - 1, {});
    } else if (f.size() != width) {
      throw InvalidArgument(log.path + ":" + std::to_string(n) + ": " + std::to_string(f.size()) +
                            " columns, the first row has " + std::to_string(width));
    }
    log.steps.push_back(v[0]);
    for (size_t k = 1; k < width; ++k) log.values[k - 1].push_back(v[k]);
  }
  if (log.steps.empty()) throw InvalidArgument(log.path + ": no rows");
  return log;
}

LossFigure PlotLossLogs(const std::string& path, const std::vector<LossLog>& logs, const LossPlotOptions& o) {
  if (logs.empty()) throw InvalidArgument("plot-loss: no loss logs");
  std::vector<size_t> cols;  // indices into LossLog::columns
  if (o.column > 0) {
    for (const auto& l : logs)
      if (size_t(o.column) > l.columns.size())
        throw InvalidArgument(l.path + ": --column " + std::to_string(o.column) + " asked, the log has columns 1-" +
                              std::to_string(l.columns.size()));
    cols.push_back(size_t(o.column - 1));
  } else {
    for (const auto& l : logs)
      if (l.columns != logs.front().columns)
        throw InvalidArgument("plot-loss: " + l.path + " has other columns than " + logs.front().path +
                              " (different objectives?); plot one column with --column N");
    for (size_t c = 0; c < logs.front().columns.size(); ++c)
      if (logs.front().columns[c] != "skipped") cols.push_back(c);
  }
  std::vector<Axes> panels;
  LossFigure fig;
  for (size_t c : cols) {
    fig.columns.push_back(logs.front().columns[c]);
    Axes a;
    const std::string& name = logs.front().columns[c];
    a.title = name == "total" ? "total loss (weighted sum)" : name == "lr" ? "learning rate" : name + " (unweighted)";
    a.x_label = "step";
    a.y_label = name == "lr" ? "lr" : "loss";
    a.log_y = o.log_y && name != "lr";
    for (size_t i = 0; i < logs.size(); ++i) {
      const LossLog& l = logs[i];
      const cv::Scalar colour = Palette(i);
      const bool smooth = o.smooth > 1 && name != "lr";
      if (smooth) {
        Line raw;
        raw.x = l.steps;
        raw.y = l.values[c];
        raw.colour = 0.3 * colour + 0.7 * kBackground;
        raw.thickness = 1;
        a.lines.push_back(raw);
      }
      Line line;
      line.label = l.label;
      line.x = l.steps;
      line.y = smooth ? MovingAverage(l.values[c], o.smooth) : l.values[c];
      line.colour = colour;
      a.lines.push_back(line);
    }
    panels.push_back(a);
  }
  const int columns = panels.size() == 1 ? 1 : panels.size() <= 4 ? 2 : 3;
  const int rows = (int(panels.size()) + columns - 1) / columns;
  cv::Mat img(40 + rows * 300, panels.size() == 1 ? 900 : columns * 430, CV_8UC3, kBackground);
  std::string title = o.title;
  if (o.smooth > 1) title += " (lines: moving average over " + std::to_string(o.smooth) + " steps; faint: raw)";
  fig.panels = DrawPanels(&img, panels, title, columns);
  fig.width = img.cols;
  fig.height = img.rows;
  WritePng(path, img);
  return fig;
}

}  // namespace chart
}  // namespace d3flow
