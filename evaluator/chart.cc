// Charts with axes, ticks, labels, legends and fitted titles on OpenCV drawing primitives (see chart.h).
#include "evaluator/chart.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "common/error.h"

namespace d3flow {
namespace chart {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickScale = 0.42, kLabelScale = 0.5, kTitleScale = 0.55;
constexpr int kTickLength = 5;
const cv::Scalar kInk(20, 20, 20), kFrame(70, 70, 70), kGrid(228, 228, 228);

struct TextBlock {
  std::vector<std::string> lines;
  double scale = 1;
  int line_height = 0;  // pixels per line (glyph height + baseline + gap)
  int ascent = 0;       // height above the baseline of the first line
  int width = 0, height = 0;
};

cv::Size TextSize(const std::string& s, double scale, int* baseline = nullptr) {
  int b = 0;
  cv::Size z = cv::getTextSize(s.empty() ? " " : s, kFont, scale, 1, &b);
  if (baseline) *baseline = b;
  if (s.empty()) z.width = 0;
  return z;
}

TextBlock Fit(const std::string& text, int width, double scale, double min_scale) {
  TextBlock b;
  if (text.empty()) return b;
  auto finish = [&](std::vector<std::string> lines, double s) {
    b.lines = std::move(lines);
    b.scale = s;
    int base = 0;
    const cv::Size one = TextSize("Hg", s, &base);
    b.ascent = one.height;
    b.line_height = one.height + base + 3;
    b.width = 0;
    for (const auto& l : b.lines) b.width = std::max(b.width, TextSize(l, s).width);
    b.height = b.line_height * int(b.lines.size());
    return b;
  };
  for (double s = scale; s >= min_scale - 1e-9; s -= 0.05)
    if (TextSize(text, s).width <= width) return finish({text}, s);
  // Wrap on spaces at the smallest scale.
  std::vector<std::string> words, lines;
  std::istringstream in(text);
  for (std::string w; in >> w;) words.push_back(w);
  std::string cur;
  for (const auto& w : words) {
    const std::string next = cur.empty() ? w : cur + " " + w;
    if (!cur.empty() && TextSize(next, min_scale).width > width) {
      lines.push_back(cur);
      cur = w;
    } else {
      cur = next;
    }
  }
  if (!cur.empty()) lines.push_back(cur);
  return finish(lines, min_scale);
}

cv::Rect Draw(cv::Mat* img, const TextBlock& b, cv::Point top_left, int width, const cv::Scalar& colour,
              bool centred) {
  if (b.lines.empty()) return {};
  int x_min = std::numeric_limits<int>::max(), x_max = std::numeric_limits<int>::min();
  for (size_t i = 0; i < b.lines.size(); ++i) {
    const int w = TextSize(b.lines[i], b.scale).width;
    const int x = centred ? top_left.x + (width - w) / 2 : top_left.x;
    const int y = top_left.y + b.ascent + int(i) * b.line_height;
    cv::putText(*img, b.lines[i], {x, y}, kFont, b.scale, colour, 1, cv::LINE_AA);
    x_min = std::min(x_min, x);
    x_max = std::max(x_max, x + w);
  }
  return {x_min, top_left.y, x_max - x_min, b.height};
}

// Text rotated 90 degrees counter-clockwise (reads bottom to top), centred vertically on centre_y, its right edge
// at right_x. Dark ink over the background (per-channel minimum).
cv::Rect DrawVertical(cv::Mat* img, const std::string& text, int right_x, int centre_y, double scale) {
  if (text.empty()) return {};
  int base = 0;
  const cv::Size z = TextSize(text, scale, &base);
  cv::Mat tmp(z.height + base + 4, z.width + 4, CV_8UC3, kBackground);
  cv::putText(tmp, text, {2, z.height + 2}, kFont, scale, kInk, 1, cv::LINE_AA);
  cv::Mat rot;
  cv::rotate(tmp, rot, cv::ROTATE_90_COUNTERCLOCKWISE);
  cv::Rect dst(right_x - rot.cols, centre_y - rot.rows / 2, rot.cols, rot.rows);
  const cv::Rect clipped = dst & cv::Rect(0, 0, img->cols, img->rows);
  if (clipped.empty()) return {};
  cv::Mat src = rot(cv::Rect(clipped.x - dst.x, clipped.y - dst.y, clipped.width, clipped.height));
  cv::Mat roi = (*img)(clipped);
  cv::min(roi, src, roi);
  return clipped;
}

double Step(const std::vector<double>& ticks, double fallback) {
  return ticks.size() >= 2 ? ticks[1] - ticks[0] : fallback;
}

struct Range {
  double lo = std::numeric_limits<double>::infinity(), hi = -std::numeric_limits<double>::infinity();
  void Add(double v) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  bool Valid() const { return lo <= hi; }
};

void Widen(double* lo, double* hi, bool log_axis) {
  if (*hi - *lo > 1e-12 * std::max(1.0, std::abs(*lo) + std::abs(*hi))) {
    const double m = 0.04 * (*hi - *lo);
    *lo -= m;
    *hi += m;
    return;
  }
  const double d = log_axis ? 0.5 : std::max(1e-6, 0.05 * std::abs(*lo)) + (*lo == 0 ? 0.5 : 0.0);
  *lo -= d;
  *hi += d;
}

// picture: drawn into the data area (keep_aspect: the data area shrinks to the picture's aspect ratio).
AxesLayout DrawAxesImpl(cv::Mat* img, const cv::Rect& area, const Axes& axes, const cv::Mat* picture,
                        bool show_x_ticks, bool keep_aspect) {
  // Data ranges.
  Range xr, yr;
  for (const auto& l : axes.lines) {
    if (l.x.size() != l.y.size())
      throw InvalidArgument("chart: line '" + l.label + "' has " + std::to_string(l.x.size()) + " x and " +
                            std::to_string(l.y.size()) + " y values");
    for (size_t k = 0; k < l.x.size(); ++k) {
      double y = l.y[k];
      if (axes.log_y) y = y > 0 ? std::log10(y) : std::numeric_limits<double>::quiet_NaN();
      if (!std::isfinite(l.x[k]) || !std::isfinite(y)) continue;
      xr.Add(l.x[k]);
      yr.Add(y);
    }
  }
  const bool fixed_x = axes.x_lo < axes.x_hi, fixed_y = axes.y_lo < axes.y_hi;
  if ((!fixed_x && !xr.Valid()) || (!fixed_y && !yr.Valid()))
    throw InvalidArgument("chart '" + axes.title + "': no finite " + (axes.log_y ? "positive " : "") +
                          "points to plot");
  AxesLayout L;
  L.log_y = axes.log_y;
  L.y_down = axes.y_down;
  L.x0 = fixed_x ? axes.x_lo : xr.lo;
  L.x1 = fixed_x ? axes.x_hi : xr.hi;
  L.y0 = fixed_y ? (axes.log_y ? std::log10(axes.y_lo) : axes.y_lo) : yr.lo;
  L.y1 = fixed_y ? (axes.log_y ? std::log10(axes.y_hi) : axes.y_hi) : yr.hi;
  if (!fixed_x) Widen(&L.x0, &L.x1, false);
  if (!fixed_y) Widen(&L.y0, &L.y1, axes.log_y);
  const double data_x0 = L.x0, data_x1 = L.x1, data_y0 = L.y0, data_y1 = L.y1;

  int tick_base = 0;
  const int tick_h = TextSize("0", kTickScale, &tick_base).height + tick_base;
  int label_base = 0;
  const int label_h = TextSize("Hg", kLabelScale, &label_base).height + label_base;
  const TextBlock title = Fit(axes.title, area.width - 16, kTitleScale, 0.4);
  const int top = area.y + (title.lines.empty() ? 8 : title.height + 8);
  const int bottom_margin = (show_x_ticks ? kTickLength + 4 + tick_h : 4) + (axes.x_label.empty() ? 4 : label_h + 8);
  std::vector<std::string> y_labels;
  int y_label_w = 0, x_label_last_w = 0;
  // Two passes: the margins depend on the tick labels, which depend on the ranges (equal aspect: on the margins).
  for (int pass = 0; pass < 2; ++pass) {
    const int left = area.x + y_label_w + kTickLength + 6 + (axes.y_label.empty() ? 4 : label_h + 8);
    const int right = area.x + area.width - std::max(10, x_label_last_w / 2 + 4);
    L.plot = cv::Rect(left, top, std::max(20, right - left), std::max(20, area.y + area.height - bottom_margin - top));
    L.x0 = data_x0;
    L.x1 = data_x1;
    L.y0 = data_y0;
    L.y1 = data_y1;
    if (picture && !picture->empty() && keep_aspect) {  // shrink the data area to the picture's aspect ratio
      const double sx = L.plot.width / (L.x1 - L.x0), sy = L.plot.height / (L.y1 - L.y0);
      const double s = std::min(sx, sy);
      L.plot.width = std::max(4, int(std::lround(s * (L.x1 - L.x0))));
      L.plot.height = std::max(4, int(std::lround(s * (L.y1 - L.y0))));
    } else if (axes.equal_aspect) {  // widen the tighter range so both axes have the same units per pixel
      const double upp = std::max((L.x1 - L.x0) / L.plot.width, (L.y1 - L.y0) / L.plot.height);
      const double cx = 0.5 * (L.x0 + L.x1), cy = 0.5 * (L.y0 + L.y1);
      L.x0 = cx - 0.5 * upp * L.plot.width;
      L.x1 = cx + 0.5 * upp * L.plot.width;
      L.y0 = cy - 0.5 * upp * L.plot.height;
      L.y1 = cy + 0.5 * upp * L.plot.height;
    }
    L.x_ticks = show_x_ticks ? NiceTicks(L.x0, L.x1, std::clamp(L.plot.width / 70, 3, 10)) : std::vector<double>{};
    L.y_ticks = axes.log_y ? LogTicks(L.y0, L.y1) : NiceTicks(L.y0, L.y1, std::clamp(L.plot.height / 38, 3, 8));
    const double xs = Step(L.x_ticks, L.x1 - L.x0), ys = Step(L.y_ticks, L.y1 - L.y0);
    y_labels.clear();
    int w = 0;
    for (double v : L.y_ticks) {
      y_labels.push_back(TickLabel(v, axes.log_y ? v : ys));
      w = std::max(w, TextSize(y_labels.back(), kTickScale).width);
    }
    x_label_last_w = L.x_ticks.empty() ? 0 : TextSize(TickLabel(L.x_ticks.back(), xs), kTickScale).width;
    if (w == y_label_w && pass > 0) break;
    y_label_w = w;
  }
  const cv::Rect& P = L.plot;

  // Grid, picture, lines (clipped to the data area), frame.
  auto px = [&](double v) { return L.Map(v, L.y0).x; };
  auto py = [&](double v) { return L.Map(L.x0, axes.log_y ? std::log10(v) : v).y; };
  if (picture && !picture->empty()) {
    cv::Mat resized;
    cv::resize(*picture, resized, P.size(), 0, 0, cv::INTER_NEAREST);
    resized.copyTo((*img)(P & cv::Rect(0, 0, img->cols, img->rows)));
  } else {
    for (double v : L.x_ticks) cv::line(*img, {int(std::lround(px(v))), P.y}, {int(std::lround(px(v))), P.y + P.height - 1}, kGrid, 1);
    for (double v : L.y_ticks) cv::line(*img, {P.x, int(std::lround(py(v)))}, {P.x + P.width - 1, int(std::lround(py(v)))}, kGrid, 1);
  }
  cv::Mat roi = (*img)(P & cv::Rect(0, 0, img->cols, img->rows));
  constexpr int kShift = 4;
  auto fixp = [&](const cv::Point2d& p) {
    return cv::Point(int(std::lround((p.x - P.x) * (1 << kShift))), int(std::lround((p.y - P.y) * (1 << kShift))));
  };
  std::vector<cv::Point2d> all_points;
  for (const auto& l : axes.lines) {
    bool have_prev = false;
    cv::Point2d prev;
    for (size_t k = 0; k < l.x.size(); ++k) {
      double y = l.y[k];
      if (axes.log_y) y = y > 0 ? std::log10(y) : std::numeric_limits<double>::quiet_NaN();
      if (!std::isfinite(l.x[k]) || !std::isfinite(y)) {
        have_prev = false;
        continue;
      }
      const cv::Point2d p = L.Map(l.x[k], y);
      if (k % 4 == 0) all_points.push_back(p);
      if (have_prev) cv::line(roi, fixp(prev), fixp(p), l.colour, l.thickness, cv::LINE_AA, kShift);
      if (!have_prev && l.mark_start && k == 0) cv::circle(roi, fixp(p), 5 << kShift, l.colour, -1, cv::LINE_AA, kShift);
      prev = p;
      have_prev = true;
    }
  }
  cv::rectangle(*img, {P.x - 1, P.y - 1}, {P.x + P.width, P.y + P.height}, kFrame, 1);

  // Ticks and their labels.
  const double xs = Step(L.x_ticks, L.x1 - L.x0);
  const int x_label_top = P.y + P.height + kTickLength + 3;
  for (double v : L.x_ticks) {
    const int x = int(std::lround(px(v)));
    cv::line(*img, {x, P.y + P.height}, {x, P.y + P.height + kTickLength}, kFrame, 1);
    const std::string s = TickLabel(v, xs);
    const cv::Size z = TextSize(s, kTickScale);
    cv::putText(*img, s, {x - z.width / 2, x_label_top + z.height}, kFont, kTickScale, kInk, 1, cv::LINE_AA);
    L.x_tick_labels.emplace_back(x - z.width / 2, x_label_top, z.width, z.height);
  }
  for (size_t i = 0; i < L.y_ticks.size(); ++i) {
    const int y = int(std::lround(py(L.y_ticks[i])));
    cv::line(*img, {P.x - 1 - kTickLength, y}, {P.x - 1, y}, kFrame, 1);
    const cv::Size z = TextSize(y_labels[i], kTickScale);
    const int x = P.x - kTickLength - 4 - z.width;
    cv::putText(*img, y_labels[i], {x, y + z.height / 2}, kFont, kTickScale, kInk, 1, cv::LINE_AA);
    L.y_tick_labels.emplace_back(x, y - z.height / 2, z.width, z.height);
  }
  // Axis labels and the title.
  if (!axes.x_label.empty()) {
    const TextBlock b = Fit(axes.x_label, P.width + 40, kLabelScale, 0.4);
    const int y = show_x_ticks ? x_label_top + tick_h + 4 : P.y + P.height + 4;
    L.x_label_box = Draw(img, b, {P.x - 20, y}, P.width + 40, kInk, true);
  }
  if (!axes.y_label.empty())
    L.y_label_box = DrawVertical(img, axes.y_label, P.x - kTickLength - 8 - y_label_w, P.y + P.height / 2, kLabelScale);
  if (!title.lines.empty())
    L.title_box = Draw(img, title, {area.x + 8, area.y + 4}, area.width - 16, kInk, true);

  // Legend in the corner of the data area with the fewest points.
  std::vector<const Line*> entries;
  for (const auto& l : axes.lines)
    if (!l.label.empty()) entries.push_back(&l);
  if (axes.legend && !entries.empty()) {
    int w = 0;
    for (const Line* l : entries) w = std::max(w, TextSize(l->label, kTickScale).width);
    const int row = tick_h + 6, lw = w + 40, lh = row * int(entries.size()) + 6;
    const cv::Rect corners[4] = {{P.x + P.width - lw - 6, P.y + 6, lw, lh},
                                 {P.x + 6, P.y + 6, lw, lh},
                                 {P.x + P.width - lw - 6, P.y + P.height - lh - 6, lw, lh},
                                 {P.x + 6, P.y + P.height - lh - 6, lw, lh}};
    int best = 0;
    size_t best_n = std::numeric_limits<size_t>::max();
    for (int c = 0; c < 4; ++c) {
      size_t n = 0;
      for (const auto& p : all_points) n += corners[c].contains(cv::Point(int(p.x), int(p.y))) ? 1 : 0;
      if (n < best_n) {
        best_n = n;
        best = c;
      }
    }
    const cv::Rect box = corners[best];
    cv::rectangle(*img, box, kBackground, cv::FILLED);
    cv::rectangle(*img, box, cv::Scalar(160, 160, 160), 1);
    for (size_t i = 0; i < entries.size(); ++i) {
      const int y = box.y + 4 + int(i) * row + row / 2;
      cv::line(*img, {box.x + 6, y}, {box.x + 28, y}, entries[i]->colour, std::max(2, entries[i]->thickness), cv::LINE_AA);
      cv::putText(*img, entries[i]->label, {box.x + 34, y + tick_h / 2 - 1}, kFont, kTickScale, kInk, 1, cv::LINE_AA);
    }
    L.legend_box = box;
  }
  return L;
}

}  // namespace

cv::Scalar Palette(size_t i) {
  // Okabe & Ito (2008): blue, vermillion, bluish green, reddish purple, orange, sky blue, yellow, black (BGR).
  static const cv::Scalar colours[] = {{178, 114, 0},  {0, 94, 213},  {115, 158, 0},  {167, 121, 204},
                                       {0, 159, 230},  {233, 180, 86}, {66, 228, 240}, {0, 0, 0}};
  return colours[i % 8];
}

cv::Point2d AxesLayout::Map(double x, double y) const {
  const double u = (x - x0) / (x1 - x0), v = (y - y0) / (y1 - y0);
  const double px = plot.x + u * plot.width;
  const double py = y_down ? plot.y + v * plot.height : plot.y + plot.height - v * plot.height;
  return {px, py};
}

std::vector<double> NiceTicks(double lo, double hi, int target) {
  std::vector<double> t;
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return t;
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * mag >= raw * 0.999) {
      step = m * mag;
      break;
    }
  const double first = std::ceil(lo / step - 1e-9);
  for (int i = 0; i <= 100; ++i) {
    const double v = (first + i) * step;
    if (v > hi + 1e-9 * step) break;
    t.push_back(std::abs(v) < 1e-9 * step ? 0.0 : v);  // no "-0"
  }
  return t;
}

std::vector<double> LogTicks(double lo10, double hi10) {
  std::vector<double> t;
  if (!(hi10 > lo10)) return t;
  const bool minor = hi10 - lo10 < 3;
  for (int e = int(std::floor(lo10)); e <= int(std::ceil(hi10)); ++e)
    for (double m : minor ? std::vector<double>{1, 2, 5} : std::vector<double>{1}) {
      const double v = m * std::pow(10.0, e), l = std::log10(v);
      if (l >= lo10 - 1e-12 && l <= hi10 + 1e-12) t.push_back(v);
    }
  return t;
}

std::string TickLabel(double value, double step) {
  char b[32];
  const double a = std::abs(value);
  if (a >= 1e5 || (a < 1e-4 && value != 0) || std::abs(step) < 1e-3) {
    std::snprintf(b, sizeof(b), "%g", value);
    return b;
  }
  const int decimals = std::clamp(int(std::ceil(-std::log10(std::abs(step)) - 1e-9)), 0, 6);
  std::snprintf(b, sizeof(b), "%.*f", decimals, value);
  return b;
}

cv::Rect DrawFittedText(cv::Mat* img, const std::string& text, cv::Point top_left, int width, double scale,
                        const cv::Scalar& colour, bool centred, double min_scale) {
  return Draw(img, Fit(text, width, scale, min_scale), top_left, width, colour, centred);
}

AxesLayout DrawAxes(cv::Mat* img, const cv::Rect& area, const Axes& axes) {
  return DrawAxesImpl(img, area, axes, nullptr, true, false);
}

AxesLayout DrawImageAxes(cv::Mat* img, const cv::Rect& area, const cv::Mat& picture, const std::string& title,
                         const std::string& x_label, const std::string& y_label, double x_extent, double y_extent) {
  Axes a;
  a.title = title;
  a.x_label = x_label;
  a.y_label = y_label;
  a.x_lo = 0;
  a.x_hi = x_extent;
  a.y_lo = 0;
  a.y_hi = y_extent;
  a.y_down = true;
  return DrawAxesImpl(img, area, a, &picture, true, true);
}

AxesLayout DrawColourBar(cv::Mat* img, const cv::Rect& area, int colormap, double lo, double hi,
                         const std::string& label) {
  if (!(hi > lo)) hi = lo + 1;
  cv::Mat ramp(256, 1, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(i, 0) = uint8_t(255 - i);  // top row = hi
  cv::Mat bar;
  cv::applyColorMap(ramp, bar, colormap);
  Axes a;
  a.y_label = label;
  a.x_lo = 0;
  a.x_hi = 1;
  a.y_lo = lo;
  a.y_hi = hi;
  return DrawAxesImpl(img, area, a, &bar, false, false);
}

cv::Rect DrawFigureTitle(cv::Mat* img, const std::string& title, int top) {
  return DrawFittedText(img, title, {8, top}, img->cols - 16, 0.65, kInk, true, 0.4);
}

std::vector<AxesLayout> DrawPanels(cv::Mat* img, const std::vector<Axes>& panels, const std::string& title,
                                   int columns) {
  if (panels.empty()) throw InvalidArgument("chart: no panels to draw");
  columns = std::max(1, std::min<int>(columns, int(panels.size())));
  const int rows = (int(panels.size()) + columns - 1) / columns;
  const cv::Rect t = DrawFigureTitle(img, title);
  const int top = t.empty() ? 4 : t.y + t.height + 6;
  const int cw = img->cols / columns, ch = (img->rows - top) / rows;
  std::vector<AxesLayout> out;
  for (size_t i = 0; i < panels.size(); ++i) {
    const int c = int(i) % columns, r = int(i) / columns;
    out.push_back(DrawAxes(img, {c * cw, top + r * ch, cw, ch}, panels[i]));
  }
  return out;
}

void WritePng(const std::string& path, const cv::Mat& img) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, img, {cv::IMWRITE_PNG_COMPRESSION, 9});  // smallest files (figures are small)
  } catch (const cv::Exception& e) {
    throw IoError(path, e.what());
  }
  if (!ok) throw IoError(path, "cannot write the PNG (cv::imwrite failed)");
}

}  // namespace chart
}  // namespace d3flow
