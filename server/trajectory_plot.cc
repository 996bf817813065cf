// Top-down trajectory plot with axes (evaluator/chart.h).
#include "server/trajectory_plot.h"

#include <opencv2/core.hpp>

#include <vector>

#include "common/error.h"
#include "evaluator/chart.h"

namespace d3flow {
namespace server {

void WriteTrajectoryPlot(const std::string& path, const eval::Trajectory& est, const eval::Trajectory* gt,
                         const std::string& title, const std::string& unit) {
  if (est.empty()) throw InvalidArgument("WriteTrajectoryPlot: empty trajectory");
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
}

}  // namespace server
}  // namespace d3flow
