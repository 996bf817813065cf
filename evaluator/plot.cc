// Trajectory plots and flow / mask / depth pictures with OpenCV's drawing functions.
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
#include "dataloader/pose.h"

namespace d3flow {
namespace eval {

namespace {

void Write(const std::string& path, const cv::Mat& m) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, m);
  } catch (const cv::Exception& e) {
    throw IoError(path, e.what());
  }
  if (!ok) throw IoError(path, "cv::imwrite failed");
}

struct Panel {
  cv::Rect r;
  double x0, x1, y0, y1;
  cv::Point Map(double x, double y) const {
    const double u = (x - x0) / std::max(1e-12, x1 - x0), v = (y - y0) / std::max(1e-12, y1 - y0);
    return {r.x + int(u * r.width), r.y + r.height - int(v * r.height)};
  }
};

Panel MakePanel(cv::Rect r, std::vector<double> xs, std::vector<double> ys, bool equal) {
  double x0 = *std::min_element(xs.begin(), xs.end()), x1 = *std::max_element(xs.begin(), xs.end());
  double y0 = *std::min_element(ys.begin(), ys.end()), y1 = *std::max_element(ys.begin(), ys.end());
  if (equal) {
    const double s = std::max({x1 - x0, (y1 - y0) * r.width / double(r.height), 1e-6});
    const double cx = 0.5 * (x0 + x1), cy = 0.5 * (y0 + y1);
    x0 = cx - 0.55 * s;
    x1 = cx + 0.55 * s;
    const double sy = s * r.height / double(r.width);
    y0 = cy - 0.55 * sy;
    y1 = cy + 0.55 * sy;
  } else {
    const double py = std::max(1e-6, 0.08 * (y1 - y0)), px = std::max(1e-6, 0.02 * (x1 - x0));
    x0 -= px;
    x1 += px;
    y0 -= py;
    y1 += py;
  }
  return {r, x0, x1, y0, y1};
}

void Polyline(cv::Mat& img, const Panel& p, const std::vector<double>& x, const std::vector<double>& y,
              const cv::Scalar& c) {
  for (size_t k = 1; k < x.size(); ++k) cv::line(img, p.Map(x[k - 1], y[k - 1]), p.Map(x[k], y[k]), c, 2, cv::LINE_AA);
}

cv::Vec3b Wheel(double angle, double mag) {
  // HSV wheel: hue from the direction, saturation from the magnitude.
  cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar((angle + M_PI) / (2 * M_PI) * 179, std::min(1.0, mag) * 255, 255));
  cv::Mat bgr;
  cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
  return bgr.at<cv::Vec3b>(0, 0);
}

}  // namespace

void PlotTrajectories(const std::string& path, const Trajectory& gt, const Trajectory& est, const std::string& title) {
  cv::Mat img(620, 1240, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Scalar cg(60, 60, 60), ce(30, 90, 230);
  auto coords = [](const Trajectory& t, int a) {
    std::vector<double> v;
    for (size_t k = 0; k < t.size(); ++k) v.push_back(t.Position(k)(a));
    return v;
  };
  auto times = [](const Trajectory& t) {
    std::vector<double> v;
    for (size_t k = 0; k < t.size(); ++k) v.push_back(t.timestamps[k]);
    return v;
  };
  if (est.empty()) throw InvalidArgument("PlotTrajectories: empty estimate");
  // Top view: x (right) against z (forward) of the camera -> world positions.
  std::vector<double> xs = coords(est, 0), zs = coords(est, 2);
  auto gx = coords(gt, 0), gz = coords(gt, 2);
  xs.insert(xs.end(), gx.begin(), gx.end());
  zs.insert(zs.end(), gz.begin(), gz.end());
  Panel top = MakePanel({40, 50, 540, 530}, xs, zs, true);
  cv::rectangle(img, top.r, cv::Scalar(200, 200, 200));
  if (!gt.empty()) Polyline(img, top, gx, gz, cg);
  Polyline(img, top, coords(est, 0), coords(est, 2), ce);
  cv::putText(img, "top view (x right, z forward)", {50, 45}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0));
  const char* names[] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    cv::Rect r(640, 50 + a * 180, 570, 160);
    std::vector<double> t = times(est), v = coords(est, a);
    auto tg = times(gt), vg = coords(gt, a);
    std::vector<double> ta = t, va = v;
    ta.insert(ta.end(), tg.begin(), tg.end());
    va.insert(va.end(), vg.begin(), vg.end());
    Panel p = MakePanel(r, ta, va, false);
    cv::rectangle(img, r, cv::Scalar(200, 200, 200));
    if (!gt.empty()) Polyline(img, p, tg, vg, cg);
    Polyline(img, p, t, v, ce);
    char b[64];
    std::snprintf(b, sizeof(b), "%s [%.2f, %.2f] vs time (s)", names[a], p.y0, p.y1);
    cv::putText(img, b, {r.x + 5, r.y + 15}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0));
  }
  cv::putText(img, title, {40, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(0, 0, 0));
  cv::putText(img, "ground truth", {1000, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cg);
  cv::putText(img, "estimate", {1120, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.5, ce);
  Write(path, img);
}

void PlotSeries(const std::string& path, const std::vector<Series>& series, const std::string& title,
                const std::string& x_label, const std::string& y_label, int smooth) {
  if (series.empty()) throw InvalidArgument("PlotSeries: no series");
  std::vector<double> xs, ys;
  for (const auto& s : series) {
    if (s.x.empty() || s.x.size() != s.y.size())
      throw InvalidArgument("PlotSeries: series '" + s.name + "' is empty or has x/y of different lengths");
    for (size_t k = 0; k < s.x.size(); ++k)
      if (std::isfinite(s.x[k]) && std::isfinite(s.y[k])) {
        xs.push_back(s.x[k]);
        ys.push_back(s.y[k]);
      }
  }
  if (xs.empty()) throw InvalidArgument("PlotSeries: no finite points");
  cv::Mat img(560, 900, CV_8UC3, cv::Scalar(255, 255, 255));
  Panel p = MakePanel({70, 50, 800, 450}, xs, ys, false);
  cv::rectangle(img, p.r, cv::Scalar(200, 200, 200));
  const cv::Scalar colours[] = {{30, 90, 230}, {40, 160, 40}, {200, 80, 30}, {150, 50, 150}, {20, 150, 200},
                                {90, 90, 90}};
  for (size_t i = 0; i < series.size(); ++i) {
    const auto& s = series[i];
    const cv::Scalar c = colours[i % 6];
    std::vector<double> x, y;
    for (size_t k = 0; k < s.x.size(); ++k)
      if (std::isfinite(s.x[k]) && std::isfinite(s.y[k])) {
        x.push_back(s.x[k]);
        y.push_back(s.y[k]);
      }
    if (smooth > 1) {
      const cv::Scalar faint = 0.35 * c + 0.65 * cv::Scalar(255, 255, 255);
      for (size_t k = 1; k < x.size(); ++k) cv::line(img, p.Map(x[k - 1], y[k - 1]), p.Map(x[k], y[k]), faint, 1);
      std::vector<double> m(y.size());
      for (size_t k = 0; k < y.size(); ++k) {
        const size_t a = k >= size_t(smooth / 2) ? k - size_t(smooth / 2) : 0, b = std::min(y.size(), k + smooth / 2 + 1);
        double sum = 0;
        for (size_t j = a; j < b; ++j) sum += y[j];
        m[k] = sum / double(b - a);
      }
      y = m;
    }
    Polyline(img, p, x, y, c);
    cv::putText(img, s.name, {p.r.x + p.r.width - 220, p.r.y + 20 + 18 * int(i)}, cv::FONT_HERSHEY_SIMPLEX, 0.5, c);
  }
  char b[128];
  std::snprintf(b, sizeof(b), "%s: [%.3g, %.3g]", x_label.c_str(), p.x0, p.x1);
  cv::putText(img, b, {p.r.x, p.r.y + p.r.height + 25}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0));
  std::snprintf(b, sizeof(b), "%s: [%.3g, %.3g]", y_label.c_str(), p.y0, p.y1);
  cv::putText(img, b, {p.r.x, p.r.y - 8}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0));
  std::string t = title;
  if (smooth > 1) t += " (lines: moving average over " + std::to_string(smooth) + ")";
  cv::putText(img, t, {p.r.x, 25}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0));
  Write(path, img);
}

void WriteFlowPng(const std::string& path, const at::Tensor& flow, int scale) {
  auto f = flow.to(at::kCPU, at::kFloat).contiguous();
  const int h = int(f.size(0)), w = int(f.size(1));
  auto a = f.accessor<float, 3>();
  double mx = 1e-6;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (std::isfinite(a[y][x][0]) && std::isfinite(a[y][x][1])) mx = std::max(mx, double(std::hypot(a[y][x][0], a[y][x][1])));
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (std::isfinite(a[y][x][0]) && std::isfinite(a[y][x][1]))
        img.at<cv::Vec3b>(y, x) = Wheel(std::atan2(a[y][x][1], a[y][x][0]), std::hypot(a[y][x][0], a[y][x][1]) / mx);
  cv::resize(img, img, {w * scale, h * scale}, 0, 0, cv::INTER_NEAREST);
  Write(path, img);
}

void WriteScalarPng(const std::string& path, const at::Tensor& values, double lo, double hi, int scale) {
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
  cv::resize(c, c, {w * scale, h * scale}, 0, 0, cv::INTER_NEAREST);
  Write(path, c);
}

int WriteKeyframeVisuals(const std::string& dir, const slam::SlamResult& r, int max_keyframes) {
  std::filesystem::create_directories(dir);
  int n = 0;
  const size_t nk = r.keyframes.size();
  const size_t step = std::max<size_t>(1, nk / size_t(std::max(1, max_keyframes)));
  for (size_t k = 0; k < nk && n < 3 * max_keyframes; k += step) {
    const auto& kf = r.keyframes[k];
    if (!kf.disps.defined()) continue;
    char base[64];
    std::snprintf(base, sizeof(base), "/kf_%06lld", (long long)kf.frame_index);
    WriteScalarPng(dir + base + "_mask.png", kf.mask, 0.0, 1.0);
    const double dmax = std::max(1e-6, kf.disps.max().item<double>());
    WriteScalarPng(dir + base + "_disp.png", kf.disps, 0.0, dmax);
    n += 2;
    if (k + 1 < nk) {  // induced (static) flow to the next keyframe from this keyframe's depth and both poses
      const auto& nx = r.keyframes[k + 1];
      auto pose = [](const slam::Pose7d& p) { return data::PoseFromVec7({p[0], p[1], p[2], p[3], p[4], p[5], p[6]}); };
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
      WriteFlowPng(dir + base + "_flow.png", flow);
      ++n;
    }
  }
  return n;
}

}  // namespace eval
}  // namespace d3flow
