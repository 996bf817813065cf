// Tests of the charts (evaluator/chart.h, evaluator/loss_plot.h): tick choice against hand-computed values, and
// the drawn pixels: frame, tick marks and labels where the layout says, the line where Map() puts it, the legend,
// an uncut title, equal aspect, log axes, pictures and colour bars; loss figures read back from the PNG.
#include "evaluator/chart.h"
#include "evaluator/loss_plot.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>

#include "common/error.h"
#include "tests/evaluator/test_data.h"

namespace d3flow {
namespace chart {
namespace {

using eval::testing::WriteTempFile;

bool Dark(const cv::Mat& img, int x, int y) {
  const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
  return p[0] + p[1] + p[2] < 3 * 140;
}

// Pixels that differ from the white background inside r (clipped to the image).
int Ink(const cv::Mat& img, cv::Rect r) {
  r &= cv::Rect(0, 0, img.cols, img.rows);
  int n = 0;
  for (int y = r.y; y < r.y + r.height; ++y)
    for (int x = r.x; x < r.x + r.width; ++x) n += img.at<cv::Vec3b>(y, x) != cv::Vec3b(255, 255, 255) ? 1 : 0;
  return n;
}

// Pixels close to `colour` (BGR) inside r.
int ColourCount(const cv::Mat& img, cv::Rect r, const cv::Scalar& colour, int tol = 40) {
  r &= cv::Rect(0, 0, img.cols, img.rows);
  int n = 0;
  for (int y = r.y; y < r.y + r.height; ++y)
    for (int x = r.x; x < r.x + r.width; ++x) {
      const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
      n += std::abs(p[0] - colour[0]) + std::abs(p[1] - colour[1]) + std::abs(p[2] - colour[2]) < tol ? 1 : 0;
    }
  return n;
}

bool Inside(const cv::Rect& r, const cv::Mat& img) {
  return r.x >= 0 && r.y >= 0 && r.x + r.width <= img.cols && r.y + r.height <= img.rows;
}

TEST(Ticks, NiceStepsByHand) {
  const std::vector<double> a = NiceTicks(0, 1, 5);
  ASSERT_EQ(a.size(), 6u);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], 0.2 * double(i), 1e-12);
  // raw step 15.8/6 = 2.63 -> 5: 0, 5, 10 inside [-3.7, 12.1].
  EXPECT_EQ(NiceTicks(-3.7, 12.1, 6), (std::vector<double>{0, 5, 10}));
  // raw step 0.0003 / 3 = 1e-4 -> 1e-4.
  const std::vector<double> c = NiceTicks(0.00101, 0.00131, 3);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_NEAR(c[0], 0.0011, 1e-15);
  EXPECT_NEAR(c[2], 0.0013, 1e-15);
  // Every step is 1, 2 or 5 x 10^k and the ticks stay inside the range.
  for (double span : {0.0123, 0.7, 3.0, 47.0, 1234.5}) {
    const std::vector<double> t = NiceTicks(-0.3 * span, span, 6);
    ASSERT_GE(t.size(), 3u) << span;
    const double step = t[1] - t[0], m = step / std::pow(10.0, std::floor(std::log10(step)));
    EXPECT_TRUE(std::abs(m - 1) < 1e-9 || std::abs(m - 2) < 1e-9 || std::abs(m - 5) < 1e-9) << span << " " << step;
    EXPECT_GE(t.front(), -0.3 * span);
    EXPECT_LE(t.back(), span * (1 + 1e-12));
  }
  EXPECT_TRUE(NiceTicks(1, 1).empty());
}

TEST(Ticks, LogDecadesAndLabels) {
  EXPECT_EQ(LogTicks(-3, 2), (std::vector<double>{1e-3, 1e-2, 1e-1, 1, 10, 100}));
  const std::vector<double> m = LogTicks(-0.5, 1.2);  // < 3 decades: 1, 2, 5 per decade inside [0.316, 15.8]
  ASSERT_EQ(m.size(), 5u);
  EXPECT_DOUBLE_EQ(m[0], 0.5);
  EXPECT_DOUBLE_EQ(m[4], 10);
  EXPECT_EQ(TickLabel(0.4, 0.2), "0.4");
  EXPECT_EQ(TickLabel(0, 0.2), "0.0");
  EXPECT_EQ(TickLabel(100, 50), "100");
  EXPECT_EQ(TickLabel(-2.5, 0.5), "-2.5");
  EXPECT_EQ(TickLabel(2.5e-4, 1e-4), "0.00025");
  EXPECT_EQ(TickLabel(2e6, 1e6), "2e+06");
}

TEST(Axes, FrameTicksLabelsLineLegendAndTitle) {
  cv::Mat img(480, 640, CV_8UC3, kBackground);
  Axes a;
  a.title = "a rather long title that would not fit the width of this panel at the normal font size, so it shrinks "
            "and then wraps onto more lines";
  a.x_label = "time [s]";
  a.y_label = "x [m]";
  Line l;
  l.label = "estimate";
  l.colour = Palette(1);
  for (int i = 0; i <= 100; ++i) {
    l.x.push_back(0.1 * i);
    l.y.push_back(0.1 * i);
  }
  a.lines = {l};
  const AxesLayout L = DrawAxes(&img, {0, 0, 640, 480}, a);
  // The data range covers the data; ticks 0, 2, ..., 10 (or a finer 1-2-5 step) lie inside it.
  EXPECT_LE(L.x0, 0.0);
  EXPECT_GE(L.x1, 10.0);
  ASSERT_GE(L.x_ticks.size(), 3u);
  ASSERT_GE(L.y_ticks.size(), 3u);
  ASSERT_EQ(L.x_tick_labels.size(), L.x_ticks.size());
  // Frame: the column left of the data area and the row below it are dark over most of their length.
  int left = 0, bottom = 0;
  for (int y = L.plot.y; y < L.plot.y + L.plot.height; ++y) left += Dark(img, L.plot.x - 1, y);
  for (int x = L.plot.x; x < L.plot.x + L.plot.width; ++x) bottom += Dark(img, x, L.plot.y + L.plot.height);
  EXPECT_GT(left, L.plot.height * 9 / 10);
  EXPECT_GT(bottom, L.plot.width * 9 / 10);
  // Tick marks below the frame at the mapped positions, equally spaced; a label under each, inside the image.
  for (size_t i = 0; i < L.x_ticks.size(); ++i) {
    const int x = int(std::lround(L.Map(L.x_ticks[i], L.y0).x));
    EXPECT_TRUE(Dark(img, x, L.plot.y + L.plot.height + 3)) << "x tick " << L.x_ticks[i];
    EXPECT_FALSE(Dark(img, x + 3, L.plot.y + L.plot.height + 3)) << "x tick " << L.x_ticks[i];
    EXPECT_GT(Ink(img, L.x_tick_labels[i]), 5) << "x tick label " << L.x_ticks[i];
    EXPECT_TRUE(Inside(L.x_tick_labels[i], img));
    if (i >= 2) {
      const double d1 = L.Map(L.x_ticks[i], 0).x - L.Map(L.x_ticks[i - 1], 0).x;
      const double d0 = L.Map(L.x_ticks[i - 1], 0).x - L.Map(L.x_ticks[i - 2], 0).x;
      EXPECT_NEAR(d1, d0, 1e-9);
    }
  }
  for (size_t i = 0; i < L.y_ticks.size(); ++i) {
    const int y = int(std::lround(L.Map(L.x0, L.y_ticks[i]).y));
    EXPECT_TRUE(Dark(img, L.plot.x - 4, y)) << "y tick " << L.y_ticks[i];
    EXPECT_GT(Ink(img, L.y_tick_labels[i]), 5);
    EXPECT_LT(L.y_tick_labels[i].x + L.y_tick_labels[i].width, L.plot.x);  // left of the frame
  }
  // Axis labels: ink below the tick labels and left of the y tick labels.
  EXPECT_GT(Ink(img, L.x_label_box), 20);
  EXPECT_GT(L.x_label_box.y, L.x_tick_labels[0].y);
  EXPECT_GT(Ink(img, L.y_label_box), 20);
  EXPECT_LT(L.y_label_box.x + L.y_label_box.width, L.y_tick_labels[0].x + 1);
  // The line passes through Map(5, 5) in its colour.
  const cv::Point2d mid = L.Map(5, 5);
  EXPECT_GT(ColourCount(img, {int(mid.x) - 2, int(mid.y) - 2, 5, 5}, l.colour), 3);
  // Legend: inside the data area, with the line's colour and text.
  ASSERT_FALSE(L.legend_box.empty());
  EXPECT_EQ(L.legend_box & L.plot, L.legend_box);
  EXPECT_GT(ColourCount(img, L.legend_box, l.colour), 20);
  // Title: wrapped (taller than one line), fully inside the image, with ink, and nothing touches the side edges.
  ASSERT_FALSE(L.title_box.empty());
  EXPECT_TRUE(Inside(L.title_box, img));
  EXPECT_GT(L.title_box.height, 30);
  EXPECT_GT(Ink(img, L.title_box), 200);
  EXPECT_EQ(Ink(img, {0, 0, 3, L.title_box.y + L.title_box.height}), 0);
  EXPECT_EQ(Ink(img, {img.cols - 3, 0, 3, L.title_box.y + L.title_box.height}), 0);
  EXPECT_LT(L.title_box.y + L.title_box.height, L.plot.y);
}

TEST(Axes, EqualAspectLogAndErrors) {
  cv::Mat img(400, 800, CV_8UC3, kBackground);
  Axes a;
  a.equal_aspect = true;
  a.lines = {{"", {0, 1, 2}, {0, 5, 1}, Palette(0), 2, true}};
  const AxesLayout L = DrawAxes(&img, {0, 0, 800, 400}, a);
  EXPECT_NEAR((L.x1 - L.x0) / L.plot.width, (L.y1 - L.y0) / L.plot.height, 1e-9);
  EXPECT_TRUE(L.legend_box.empty());  // no labelled line
  Axes g;
  g.log_y = true;
  g.lines = {{"loss", {0, 1, 2, 3}, {100, 10, 1, 0.01}, Palette(2), 2, false}};
  const AxesLayout G = DrawAxes(&img, {0, 0, 400, 400}, g);
  ASSERT_GE(G.y_ticks.size(), 4u);
  for (size_t i = 1; i < G.y_ticks.size(); ++i) {
    EXPECT_GT(G.y_ticks[i], G.y_ticks[i - 1]);
    EXPECT_LT(G.Map(0, std::log10(G.y_ticks[i])).y, G.Map(0, std::log10(G.y_ticks[i - 1])).y);  // up the image
  }
  EXPECT_NEAR(G.Map(0, std::log10(0.01)).y - G.Map(0, std::log10(0.1)).y,
              G.Map(0, std::log10(0.1)).y - G.Map(0, std::log10(1.0)).y, 1e-9);  // decades equally spaced
  Axes bad;
  bad.lines = {{"x", {0, 1}, {1}, Palette(0), 2, false}};
  EXPECT_THROW(DrawAxes(&img, {0, 0, 400, 400}, bad), InvalidArgument);
  Axes empty;
  empty.log_y = true;
  empty.lines = {{"x", {0, 1}, {-1, 0}, Palette(0), 2, false}};
  EXPECT_THROW(DrawAxes(&img, {0, 0, 400, 400}, empty), InvalidArgument);
}

TEST(Axes, PictureKeepsItsAspectAndColourBarRunsLoToHi) {
  cv::Mat img(500, 700, CV_8UC3, kBackground);
  cv::Mat pic(30, 40, CV_8UC3, cv::Scalar(0, 0, 255));
  const AxesLayout L = DrawImageAxes(&img, {0, 0, 560, 500}, pic, "mask", "x [px]", "y [px]", 320, 240);
  EXPECT_NEAR(double(L.plot.width) / L.plot.height, 40.0 / 30.0, 0.02);
  EXPECT_GT(ColourCount(img, {L.plot.x + 5, L.plot.y + 5, L.plot.width - 10, L.plot.height - 10}, {0, 0, 255}, 10),
            (L.plot.width - 10) * (L.plot.height - 10) * 9 / 10);
  EXPECT_TRUE(L.y_down);
  EXPECT_LT(L.Map(0, 0).y, L.Map(0, 240).y);  // y = 0 at the top, as in images
  EXPECT_DOUBLE_EQ(L.x_ticks.back(), 300);
  const AxesLayout B = DrawColourBar(&img, {580, 20, 110, 460}, cv::COLORMAP_VIRIDIS, 0, 1, "M_d");
  cv::Mat ends(2, 1, CV_8UC1);
  ends.at<uint8_t>(0, 0) = 255;
  ends.at<uint8_t>(1, 0) = 0;
  cv::Mat ref;
  cv::applyColorMap(ends, ref, cv::COLORMAP_VIRIDIS);
  const cv::Vec3b top = ref.at<cv::Vec3b>(0, 0), low = ref.at<cv::Vec3b>(1, 0);
  const int cx = B.plot.x + B.plot.width / 2;
  EXPECT_GT(ColourCount(img, {cx - 1, B.plot.y, 3, 3}, cv::Scalar(top[0], top[1], top[2]), 30), 0);
  EXPECT_GT(ColourCount(img, {cx - 1, B.plot.y + B.plot.height - 3, 3, 3}, cv::Scalar(low[0], low[1], low[2]), 30), 0);
  EXPECT_DOUBLE_EQ(B.y_ticks.front(), 0.0);
  EXPECT_DOUBLE_EQ(B.y_ticks.back(), 1.0);
  EXPECT_TRUE(B.x_ticks.empty());
}

std::string LossCsv(int steps, double scale) {
  std::string s;
  char b[256];
  for (int t = 0; t < steps; ++t) {
    const double e = std::exp(-t / 30.0) * scale;
    // step, total, art_mask, flow, geo, prior_mask, lr, skipped (trainer.cc's layout, terms sorted by name)
    std::snprintf(b, sizeof(b), "%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6g,0\n", t, 100 * e + 5, 0.6 * e, 1 + e, e, 0.7,
                  2.5e-4 * (t + 1) / steps);
    s += b;
  }
  return s;
}

TEST(LossPlot, EveryTermGetsAPanelAndTheFileIsWhatItSays) {
  const std::string a = WriteTempFile("loss_a.csv", LossCsv(120, 1.0));
  const std::string b = WriteTempFile("loss_b.csv", LossCsv(80, 2.0));
  const LossLog la = ReadLossLog(a + ":full"), lb = ReadLossLog(b);
  EXPECT_EQ(la.label, "full");
  EXPECT_EQ(lb.label, b);
  EXPECT_EQ(la.columns, (std::vector<std::string>{"total", "art_mask", "flow", "geo", "prior_mask", "lr", "skipped"}));
  ASSERT_EQ(la.steps.size(), 120u);
  EXPECT_NEAR(la.values[2][0], 2.0, 1e-6);  // flow (column 3) at step 0
  const std::string png = WriteTempFile("loss.png", "");
  LossPlotOptions o;
  o.title = "loss of two runs";
  const LossFigure f = PlotLossLogs(png, {la, lb}, o);
  EXPECT_EQ(f.columns, (std::vector<std::string>{"total", "art_mask", "flow", "geo", "prior_mask", "lr"}));
  ASSERT_EQ(f.panels.size(), 6u);
  const cv::Mat img = cv::imread(png, cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, f.width);
  EXPECT_EQ(img.rows, f.height);
  for (const AxesLayout& p : f.panels) {
    EXPECT_TRUE(Inside(p.plot, img));
    int frame = 0;
    for (int y = p.plot.y; y < p.plot.y + p.plot.height; ++y) frame += Dark(img, p.plot.x - 1, y);
    EXPECT_GT(frame, p.plot.height * 9 / 10);
    for (size_t run = 0; run < 2; ++run)  // both runs are drawn in every panel (not counting the legend)
      EXPECT_GT(ColourCount(img, p.plot, Palette(run)) - ColourCount(img, p.legend_box, Palette(run)), 50) << run;
    EXPECT_GT(Ink(img, p.title_box), 50);
    EXPECT_GE(p.x_ticks.size(), 3u);
  }
  // Header lines name the columns; a ragged row is an error naming the file and line.
  const std::string h = WriteTempFile("loss_h.csv", "step,total,photo,lr\n0,3,2,1e-4\n1,2,1,1e-4\n");
  EXPECT_EQ(ReadLossLog(h).columns, (std::vector<std::string>{"total", "photo", "lr"}));
  const std::string r = WriteTempFile("loss_r.csv", "0,1,2\n1,2\n");
  try {
    ReadLossLog(r);
    ADD_FAILURE() << "ragged row accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find(r + ":2"), std::string::npos) << e.what();
  }
  EXPECT_THROW(PlotLossLogs(png, {la, ReadLossLog(h)}, o), InvalidArgument);  // different objectives
  o.column = 9;
  EXPECT_THROW(PlotLossLogs(png, {la}, o), InvalidArgument);
  EXPECT_THROW(PlotLossLogs("/nonexistent_dir/x.png", {la}, {}), IoError);
}

}  // namespace
}  // namespace chart
}  // namespace d3flow
