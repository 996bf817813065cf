// Top-down trajectory plot with OpenCV drawing primitives; without OpenCV (the GPU machine's build) the same
// lines and start markers drawn in plain C++, without the text labels, written through dataloader/image_io.h.
#include "server/trajectory_plot.h"

#ifdef D3FLOW_SERVER_HAS_OPENCV
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#else
#include <cmath>
#include <fstream>

#include "dataloader/image_io.h"
#endif

#include <algorithm>
#include <cstdio>
#include <limits>

#include "common/error.h"

namespace d3flow {
namespace server {

void WriteTrajectoryPlot(const std::string& path, const eval::Trajectory& est, const eval::Trajectory* gt,
                         const std::string& title) {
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
  if (est.empty()) throw InvalidArgument("WriteTrajectoryPlot: empty trajectory");
  const double span = std::max({hi_x - lo_x, hi_z - lo_z, 1e-6});
  const double scale = (size - 2 * margin) / span;
  auto px = [&](const Eigen::Vector3d& p) {
#ifdef D3FLOW_SERVER_HAS_OPENCV
    return cv::Point(int(margin + (p.x() - lo_x) * scale), int(size - margin - (p.z() - lo_z) * scale));
#else
    return std::make_pair(int(margin + (p.x() - lo_x) * scale), int(size - margin - (p.z() - lo_z) * scale));
#endif
  };
#ifdef D3FLOW_SERVER_HAS_OPENCV
  cv::Mat img(size, size, CV_8UC3, cv::Scalar(255, 255, 255));
  auto draw = [&](const eval::Trajectory& t, const cv::Scalar& color) {
    for (size_t i = 1; i < t.size(); ++i) cv::line(img, px(t.Position(i - 1)), px(t.Position(i)), color, 2, cv::LINE_AA);
    cv::circle(img, px(t.Position(0)), 5, color, -1, cv::LINE_AA);
  };
  if (gt) draw(*gt, cv::Scalar(40, 160, 40));
  draw(est, cv::Scalar(200, 80, 20));
  cv::putText(img, title, cv::Point(10, 22), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(img, gt ? "blue: estimate (aligned)  green: ground truth  (x right, z up; metres)"
                      : "estimate (x right, z up)",
              cv::Point(10, size - 12), cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(60, 60, 60), 1, cv::LINE_AA);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.3f m", span);
  cv::putText(img, std::string("extent ") + buf, cv::Point(size - 150, 22), cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(60, 60, 60), 1, cv::LINE_AA);
  if (!cv::imwrite(path, img)) throw IoError(path, "cannot write the plot");
#else
  (void)title;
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
