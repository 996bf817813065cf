// Trajectory plots and flow / mask / depth figures, drawn with axes by evaluator/chart.h.
#include "evaluator/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include "common/error.h"
#include "evaluator/chart.h"
#include "core/geometry/pose.h"

namespace d3flow {
namespace eval {

namespace {

std::vector<double> Coords(const Trajectory& t, int axis) {
  std::vector<double> v;
  for (size_t k = 0; k < t.size(); ++k) v.push_back(t.Position(k)(axis));
  return v;
}

// HSV wheel: hue from the direction, saturation from the magnitude (0..1).
cv::Vec3b Wheel(double angle, double mag) {
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((angle + M_PI) / (2 * M_PI) * 179, std::min(1.0, mag) * 255, 255));
  cv::Mat bgr;
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  return bgr.at<cv::Vec3b>(0, 0);
}

// A figure big enough for a picture of w x h shown at `scale`, plus axes and a legend column of `legend_w` pixels.
cv::Mat PictureFigure(int w, int h, int scale, int legend_w) {
  const int pw = std::clamp(w * scale, 240, 1200), ph = std::clamp(h * scale * pw / std::max(1, w * scale), 120, 900);
  return cv::Mat(ph + 110, pw + 110 + legend_w, CV_8UC3, chart::kBackground);
}

}  // namespace

void PlotTrajectories(const std::string& path, const Trajectory& gt, const Trajectory& est, const std::string& title,
                      const std::string& unit) {
  if (est.empty()) throw InvalidArgument("PlotTrajectories: empty estimate");
  cv::Mat img(700, 1300, CV_8UC3, chart::kBackground);
  const cv::Scalar cg(150, 150, 150), ce = chart::Palette(1);
  const std::string u = " [" + unit + "]";
  const bool timed = est.has_timestamps && (gt.empty() || gt.has_timestamps);
  std::vector<double> te, tg;
  for (double t : est.timestamps) te.push_back(t);
  for (double t : gt.timestamps) tg.push_back(t);
  if (timed && !te.empty()) {  // time since the first pose
    const double t0 = std::min(te.front(), tg.empty() ? te.front() : tg.front());
    for (double& t : te) t -= t0;
    for (double& t : tg) t -= t0;
  }
  const cv::Rect t = chart::DrawFigureTitle(&img, title);
  const int top = t.y + t.height + 4;
  // Top view: x (right) against z (forward) of the camera -> world positions.
  chart::Axes view;
  view.title = "top view (x right, z forward)";
  view.x_label = "x" + u;
  view.y_label = "z" + u;
  view.equal_aspect = true;
  // The ground truth drawn wider and first, so it stays visible under an estimate that matches it.
  if (!gt.empty()) view.lines.push_back({"ground truth", Coords(gt, 0), Coords(gt, 2), cg, 4, true});
  view.lines.push_back({gt.empty() ? "estimate" : "estimate (aligned)", Coords(est, 0), Coords(est, 2), ce, 2, true});
  chart::DrawAxes(&img, {0, top, 620, img.rows - top}, view);
  const char* names[] = {"x", "y", "z"};
  const int ph = (img.rows - top) / 3;
  for (int a = 0; a < 3; ++a) {
    chart::Axes p;
    p.title = std::string(names[a]) + " against " + (timed ? "time" : "frame");
    p.x_label = timed ? "time [s]" : "frame";
    p.y_label = names[a] + u;
    p.legend = a == 0;
    if (!gt.empty()) p.lines.push_back({"ground truth", tg, Coords(gt, a), cg, 4, false});
    p.lines.push_back({gt.empty() ? "estimate" : "estimate (aligned)", te, Coords(est, a), ce, 2, false});
    chart::DrawAxes(&img, {620, top + a * ph, img.cols - 620, ph}, p);
  }
  chart::WritePng(path, img);
}

void WriteFlowPng(const std::string& path, const at::Tensor& flow, int scale, const std::string& title,
                  double pixel_size) {
  auto f = flow.to(at::kCPU, at::kFloat).contiguous();
  const int h = int(f.size(0)), w = int(f.size(1));
  auto a = f.accessor<float, 3>();
  // Colours scale with the 98th percentile of the magnitudes (a few outliers -- pixels of almost zero depth -- would
  // otherwise wash everything out); larger flows saturate at the rim colour.
  std::vector<double> mags;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (std::isfinite(a[y][x][0]) && std::isfinite(a[y][x][1])) mags.push_back(std::hypot(a[y][x][0], a[y][x][1]));
  double mx = 1e-6;
  if (!mags.empty()) {
    const size_t k = std::min(mags.size() - 1, size_t(0.98 * double(mags.size())));
    std::nth_element(mags.begin(), mags.begin() + std::ptrdiff_t(k), mags.end());
    mx = std::max(mx, mags[k]);
  }
  cv::Mat pic(h, w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (std::isfinite(a[y][x][0]) && std::isfinite(a[y][x][1]))
        pic.at<cv::Vec3b>(y, x) = Wheel(std::atan2(a[y][x][1], a[y][x][0]), std::hypot(a[y][x][0], a[y][x][1]) / mx);
  cv::Mat img = PictureFigure(w, h, scale, 170);
  const cv::Rect t = chart::DrawFigureTitle(&img, title.empty() ? "flow" : title);
  const int top = t.y + t.height + 2;
  chart::DrawImageAxes(&img, {0, top, img.cols - 170, img.rows - top}, pic, "", "x [px]", "y [px]", w * pixel_size,
                       h * pixel_size);
  // Legend: the colour wheel (direction -> hue, magnitude -> saturation) with the largest magnitude.
  const int r = 55, cx = img.cols - 85, cy = top + 40 + r;
  for (int y = -r; y <= r; ++y)
    for (int x = -r; x <= r; ++x) {
      const double m = std::hypot(x, y) / r;
      if (m <= 1.0) img.at<cv::Vec3b>(cy + y, cx + x) = Wheel(std::atan2(double(y), double(x)), m);
    }
  cv::circle(img, {cx, cy}, r, cv::Scalar(70, 70, 70), 1, cv::LINE_AA);
  cv::arrowedLine(img, {cx, cy}, {cx + r + 14, cy}, cv::Scalar(40, 40, 40), 1, cv::LINE_AA, 0, 0.2);
  cv::arrowedLine(img, {cx, cy}, {cx, cy + r + 14}, cv::Scalar(40, 40, 40), 1, cv::LINE_AA, 0, 0.2);
  cv::putText(img, "+x", {cx + r + 2, cy - 6}, cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  cv::putText(img, "+y", {cx + 6, cy + r + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(20, 20, 20), 1, cv::LINE_AA);
  char b[96];
  std::snprintf(b, sizeof(b), "rim: |flow| >= %.3g px (98th percentile)", mx * pixel_size);
  int y = cy + r + 24;
  for (const char* line : {"hue: direction", static_cast<const char*>(b), "centre: 0, black: no flow"})
    y += chart::DrawFittedText(&img, line, {img.cols - 168, y}, 164, 0.42, cv::Scalar(20, 20, 20)).height + 4;
  chart::WritePng(path, img);
}

void WriteScalarPng(const std::string& path, const at::Tensor& values, double lo, double hi, int scale,
                    const std::string& title, const std::string& value_label, double pixel_size) {
  auto v = values.to(at::kCPU, at::kFloat).contiguous();
  const int h = int(v.size(0)), w = int(v.size(1));
  cv::Mat g(h, w, CV_8UC1);
  auto a = v.accessor<float, 2>();
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const double t = std::isfinite(a[y][x]) ? (a[y][x] - lo) / std::max(1e-12, hi - lo) : 0.0;
      g.at<uint8_t>(y, x) = uint8_t(std::clamp(t, 0.0, 1.0) * 255);
    }
  cv::Mat c;
  cv::applyColorMap(g, c, cv::COLORMAP_VIRIDIS);
  cv::Mat img = PictureFigure(w, h, scale, 110);
  const cv::Rect t = chart::DrawFigureTitle(&img, title.empty() ? value_label : title);
  const int top = t.y + t.height + 2;
  const chart::AxesLayout L = chart::DrawImageAxes(&img, {0, top, img.cols - 110, img.rows - top}, c, "", "x [px]",
                                                   "y [px]", w * pixel_size, h * pixel_size);
  chart::DrawColourBar(&img, {img.cols - 110, L.plot.y - 8, 100, L.plot.height + 16}, cv::COLORMAP_VIRIDIS, lo, hi,
                       value_label);
  chart::WritePng(path, img);
}

int WriteKeyframeVisuals(const std::string& dir, const slam::SlamResult& r, int max_keyframes,
                         const std::string& length_unit) {
  std::filesystem::create_directories(dir);
  int n = 0;
  const size_t nk = r.keyframes.size();
  const size_t step = std::max<size_t>(1, nk / size_t(std::max(1, max_keyframes)));
  for (size_t k = 0; k < nk && n < 3 * max_keyframes; k += step) {
    const auto& kf = r.keyframes[k];
    if (!kf.disps.defined()) continue;
    char base[64];
    std::snprintf(base, sizeof(base), "/kf_%06lld", (long long)kf.frame_index);
    const std::string kfname = "keyframe " + std::to_string(k) + " (frame " + std::to_string(kf.frame_index) + ")";
    // The maps are at 1/8 of the working resolution; the axes count pixels of the working image.
    WriteScalarPng(dir + base + "_mask.png", kf.mask, 0.0, 1.0, 8, kfname + ": dynamic mask M_d",
                   "M_d (1 static, 0 dynamic)", 8.0);
    const double dmax = std::max(1e-6, kf.disps.max().item<double>());
    WriteScalarPng(dir + base + "_disp.png", kf.disps, 0.0, dmax, 8, kfname + ": inverse depth",
                   "inverse depth [1/" + length_unit + "]", 8.0);
    n += 2;
    if (k + 1 < nk) {  // induced (static) flow to the next keyframe from this keyframe's depth and both poses
      const auto& nx = r.keyframes[k + 1];
      auto pose = [](const geo::Pose7& p) { return geo::PoseFromVec7({p[0], p[1], p[2], p[3], p[4], p[5], p[6]}); };
      const Eigen::Isometry3d Tji = pose(nx.pose_cw) * pose(kf.pose_cw).inverse();
      const int64_t h = kf.disps.size(0), w = kf.disps.size(1);
      auto flow = at::full({h, w, 2}, std::numeric_limits<float>::quiet_NaN());
      auto fa = flow.accessor<float, 3>();
      auto da = kf.disps.accessor<float, 2>();
      const auto& K = kf.intrinsics;
      for (int64_t y = 0; y < h; ++y)
        for (int64_t x = 0; x < w; ++x) {
          const double d = da[y][x];
          if (!(d > 0)) continue;
          const Eigen::Vector3d X = Tji * Eigen::Vector3d((x - K[2]) / K[0] / d, (y - K[3]) / K[1] / d, 1.0 / d);
          if (X.z() <= 1e-6) continue;
          fa[y][x][0] = float(K[0] * X.x() / X.z() + K[2] - x);
          fa[y][x][1] = float(K[1] * X.y() / X.z() + K[3] - y);
        }
      WriteFlowPng(dir + base + "_flow.png", flow, 8,
                   kfname + ": induced (static) flow to keyframe " + std::to_string(k + 1), 8.0);
      ++n;
    }
  }
  return n;
}

}  // namespace eval
}  // namespace d3flow
