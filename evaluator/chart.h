// Charts with real axes, drawn with OpenCV (torch-free; built only with D3FLOW_WITH_OPENCV): a data area with a
// frame, "nice" ticks (1-2-5 x 10^k, or decades on a log axis) with labels and light grid lines, axis labels with
// units, a legend placed in the emptiest corner, and a title that is shrunk, then wrapped, so it is never cut off.
// Used by every picture the tools write: trajectory plots (evaluator/plot.h, server/trajectory_plot.h), loss curves
// (`d3flow plot-loss`) and the keyframe mask / depth / flow figures (pictures in axes, with a colour bar or a
// flow-colour wheel as the legend).
//
// Pixel geometry is returned (AxesLayout) so callers and tests know where the plot area, ticks, title and legend
// are. Colours are OpenCV BGR.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

namespace d3flow {
namespace chart {

// Okabe-Ito colours (colour-blind safe), BGR; Palette(i) cycles through them.
cv::Scalar Palette(size_t i);
const cv::Scalar kBackground(255, 255, 255);

struct Line {
  std::string label;            // "" = not in the legend
  std::vector<double> x, y;     // same length; a non-finite point breaks the line
  cv::Scalar colour = Palette(0);
  int thickness = 2;
  bool mark_start = false;      // a filled circle on the first point (trajectories)
};

struct Axes {
  std::string title;            // above the data area; shrunk / wrapped to fit its width
  std::string x_label, y_label; // with units, e.g. "x [m]"
  std::vector<Line> lines;
  bool equal_aspect = false;    // the same data units per pixel on both axes (top views of trajectories)
  bool log_y = false;           // log10 y axis (non-positive values are dropped)
  bool legend = true;           // a legend when any line has a label
  bool y_down = false;          // y grows downwards (image rows)
  // Fixed ranges when lo < hi; otherwise from the data, with a 4 % margin.
  double x_lo = 0, x_hi = 0, y_lo = 0, y_hi = 0;
};

struct AxesLayout {
  cv::Rect plot;                     // the data area (the frame is drawn on its border)
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;  // data values at the left/right and bottom/top edges (log10 when log_y)
  bool log_y = false, y_down = false;
  std::vector<double> x_ticks, y_ticks;   // tick values (data units, not log10)
  std::vector<cv::Rect> x_tick_labels, y_tick_labels;  // where their labels were drawn
  cv::Rect title_box, x_label_box, y_label_box, legend_box;  // empty when absent
  // Pixel of a data point (y is log10'd here when log_y).
  cv::Point2d Map(double x, double y) const;
};

// Ticks for [lo, hi]: multiples of a 1-2-5 x 10^k step, about `target` of them, all inside [lo, hi].
std::vector<double> NiceTicks(double lo, double hi, int target = 6);
// Ticks of a log10 axis spanning [10^lo10, 10^hi10]: the decades inside, plus 2x and 5x when fewer than 3 decades.
std::vector<double> LogTicks(double lo10, double hi10);
// A tick label: no more decimals than the step needs; %g for very large/small values.
std::string TickLabel(double value, double step);

// Draws text so that it fits `width` pixels: FONT_HERSHEY_SIMPLEX at `scale`, shrunk step by step down to
// `min_scale`, then wrapped on spaces into several lines (never cut). `top_left` is the corner of the first line's
// box; returns the box of everything drawn. centred: each line centred in [x, x + width).
cv::Rect DrawFittedText(cv::Mat* img, const std::string& text, cv::Point top_left, int width, double scale,
                        const cv::Scalar& colour, bool centred = false, double min_scale = 0.4);

// Draws an axes (frame, ticks, tick labels, grid, axis labels, title, lines, legend) inside `area`.
// Throws d3flow::InvalidArgument when a line's x and y differ in length or no line has a finite point
// (a log axis: a positive one).
AxesLayout DrawAxes(cv::Mat* img, const cv::Rect& area, const Axes& axes);

// A picture (BGR, any size) inside axes whose x / y run over [0, x_extent] and [0, y_extent] (e.g. pixels),
// y downwards as in images; the picture keeps its aspect ratio.
AxesLayout DrawImageAxes(cv::Mat* img, const cv::Rect& area, const cv::Mat& picture, const std::string& title,
                         const std::string& x_label, const std::string& y_label, double x_extent, double y_extent);

// A vertical colour bar of an OpenCV colour map (cv::COLORMAP_*) for values [lo, hi] with ticks and a label.
AxesLayout DrawColourBar(cv::Mat* img, const cv::Rect& area, int colormap, double lo, double hi,
                         const std::string& label);

// A figure title centred over the whole image width in the band [top, top + height). Returns its box.
cv::Rect DrawFigureTitle(cv::Mat* img, const std::string& title, int top = 6);

// A figure of panels in a grid (columns x rows), each drawn with DrawAxes, and a figure title above them.
// width/height: the whole image. Returns the panels' layouts.
std::vector<AxesLayout> DrawPanels(cv::Mat* img, const std::vector<Axes>& panels, const std::string& title,
                                   int columns);

// Writes a PNG. Throws d3flow::IoError naming the path when it cannot be written.
void WritePng(const std::string& path, const cv::Mat& img);

}  // namespace chart
}  // namespace d3flow
