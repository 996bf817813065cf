// Top-down trajectory plot: with OpenCV, axes, ticks, legend and title (evaluator/chart.h); without OpenCV (the GPU
// machine's build) the same lines and start markers drawn in plain C++, without text, written through
// dataloader/image_io.h.
#include "server/trajectory_plot.h"

#ifdef D3FLOW_SERVER_HAS_OPENCV
#include <opencv2/core.hpp>

#include "evaluator/chart.h"
#else
#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>

#include "dataloader/image_io.h"
#endif

#include <vector>

#include "common/error.h"

namespace d3flow {
namespace server {

void WriteTrajectoryPlot(const std::string& path, const eval::Trajectory& est, const eval::Trajectory* gt,
                         const std::string& title, const std::string& unit) {
  if (est.empty()) throw InvalidArgument("WriteTrajectoryPlot: empty trajectory");
#ifdef D3FLOW_SERVER_HAS_OPENCV
  auto line = [](const eval::Trajectory& t, const std::string& label, const cv::Scalar& colour, int thickness) {
    chart::Line l;
    l.thickness = thickness;
    l.label = label;
    l.colour = colour;
    l.mark_start = true;
    for (size_t i = 0; i < t.size(); ++i) {
      l.x.push_back(t.Position(i).x());
      l.y.push_back(t.Position(i).z());
    }
    return l;
  };
  cv::Mat img(700, 700, CV_8UC3, chart::kBackground);
  const cv::Rect t = chart::DrawFigureTitle(&img, title);
  chart::Axes a;
  a.title = "top view (x right, z forward; dot = start)";
  a.x_label = "x [" + unit + "]";
  a.y_label = "z [" + unit + "]";
  a.equal_aspect = true;
  if (gt && !gt->empty()) a.lines.push_back(line(*gt, "ground truth", cv::Scalar(150, 150, 150), 4));
  a.lines.push_back(line(est, gt && !gt->empty() ? "estimate (aligned)" : "estimate", chart::Palette(1), 2));
  const int top = t.y + t.height + 4;
  chart::DrawAxes(&img, {0, top, img.cols, img.rows - top}, a);
  chart::WritePng(path, img);
#else
  (void)title;
  (void)unit;
  const int size = 640, margin = 40;
  double lo_x = std::numeric_limits<double>::max(), hi_x = -lo_x, lo_z = lo_x, hi_z = -lo_x;
  auto extend = [&](const eval::Trajectory& t) {
    for (size_t i = 0; i < t.size(); ++i) {
      const Eigen::Vector3d p = t.Position(i);
      lo_x = std::min(lo_x, p.x());
      hi_x = std::max(hi_x, p.x());
      lo_z = std::min(lo_z, p.z());
      hi_z = std::max(hi_z, p.z());
    }
  };
  extend(est);
  if (gt) extend(*gt);
  const double span = std::max({hi_x - lo_x, hi_z - lo_z, 1e-6});
  const double scale = (size - 2 * margin) / span;
  auto px = [&](const Eigen::Vector3d& p) {
    return std::make_pair(int(margin + (p.x() - lo_x) * scale), int(size - margin - (p.z() - lo_z) * scale));
  };
  data::ImageU8 img(size, size, 3, 255);
  auto dot = [&](int x, int y, int r, const uint8_t* c) {
    for (int dy = -r; dy <= r; ++dy)
      for (int dx = -r; dx <= r; ++dx)
        if (dx * dx + dy * dy <= r * r && x + dx >= 0 && y + dy >= 0 && x + dx < size && y + dy < size)
          for (int k = 0; k < 3; ++k) img.at(y + dy, x + dx, k) = c[k];
  };
  auto draw = [&](const eval::Trajectory& t, const uint8_t* c) {  // RGB
    for (size_t i = 1; i < t.size(); ++i) {
      const auto a = px(t.Position(i - 1)), b = px(t.Position(i));
      const int n = std::max({std::abs(b.first - a.first), std::abs(b.second - a.second), 1});
      for (int s = 0; s <= n; ++s)
        dot(a.first + (b.first - a.first) * s / n, a.second + (b.second - a.second) * s / n, 1, c);
    }
    const auto p0 = px(t.Position(0));
    dot(p0.first, p0.second, 5, c);
  };
  static const uint8_t kGreen[3] = {40, 160, 40}, kBlue[3] = {20, 80, 200};
  if (gt) draw(*gt, kGreen);
  draw(est, kBlue);
  const std::string png = data::EncodePng(img);
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(png.data(), std::streamsize(png.size()));
  if (!f) throw IoError(path, "cannot write the plot");
#endif
}

}  // namespace server
}  // namespace d3flow
