// Pair selection with OpenCV: GFTT + pyramidal LK (forward-backward), findEssentialMat + recoverPose.
#include "dataloader/pairs.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include <algorithm>
#include <cmath>

#include "common/error.h"

namespace d3flow {
namespace data {

void PairSelectionOptions::Validate() const {
  const std::string o = "PairSelectionOptions";
  D3FLOW_CHECK_OPTION(window >= 1 && window <= 1000, o, "window", std::to_string(window));
  D3FLOW_CHECK_OPTION(flow_lo >= 0, o, "flow_lo", std::to_string(flow_lo));
  D3FLOW_CHECK_OPTION(flow_hi > flow_lo, o, "flow_hi", std::to_string(flow_hi) + " (flow_lo " + std::to_string(flow_lo) + ")");
  D3FLOW_CHECK_OPTION(max_corners >= 8, o, "max_corners", std::to_string(max_corners));
  D3FLOW_CHECK_OPTION(corner_quality > 0 && corner_quality < 1, o, "corner_quality", std::to_string(corner_quality));
  D3FLOW_CHECK_OPTION(min_tracks >= 5, o, "min_tracks", std::to_string(min_tracks));
  D3FLOW_CHECK_OPTION(min_inliers >= 5, o, "min_inliers", std::to_string(min_inliers));
  D3FLOW_CHECK_OPTION(min_inlier_ratio >= 0 && min_inlier_ratio <= 1, o, "min_inlier_ratio", std::to_string(min_inlier_ratio));
  D3FLOW_CHECK_OPTION(min_parallax_deg >= 0, o, "min_parallax_deg", std::to_string(min_parallax_deg));
  D3FLOW_CHECK_OPTION(ransac_threshold_px > 0, o, "ransac_threshold_px", std::to_string(ransac_threshold_px));
  D3FLOW_CHECK_OPTION(fb_max_error_px > 0, o, "fb_max_error_px", std::to_string(fb_max_error_px));
}

struct PairSelector::Impl {
  struct Frame {
    int index;
    cv::Mat gray;
    std::vector<cv::Mat> pyramid;
    std::vector<cv::Point2f> corners;
    Intrinsics K;
  };
  PairSelectionOptions opt;
  std::deque<Frame> frames;
  int next = 0;
  const cv::Size win{21, 21};
  const int levels = 3;

  bool Evaluate(const Frame& a, const Frame& b, PairCandidate* out) {
    out->i = a.index;
    out->j = b.index;
    if (int(a.corners.size()) < opt.min_tracks) return false;
    std::vector<cv::Point2f> pb, pa_back;
    std::vector<uchar> st, st2;
    std::vector<float> err, err2;
    const cv::TermCriteria tc(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
    cv::calcOpticalFlowPyrLK(a.pyramid, b.pyramid, a.corners, pb, st, err, win, levels, tc);
    cv::calcOpticalFlowPyrLK(b.pyramid, a.pyramid, pb, pa_back, st2, err2, win, levels, tc);
    std::vector<cv::Point2f> ka, kb;
    double flow_sum = 0;
    const float W = float(a.gray.cols), H = float(a.gray.rows);
    for (size_t k = 0; k < a.corners.size(); ++k) {
      if (!st[k] || !st2[k]) continue;
      if (cv::norm(pa_back[k] - a.corners[k]) > opt.fb_max_error_px) continue;
      if (pb[k].x < 0 || pb[k].y < 0 || pb[k].x > W - 1 || pb[k].y > H - 1) continue;
      ka.push_back(a.corners[k]);
      kb.push_back(pb[k]);
      flow_sum += cv::norm(pb[k] - a.corners[k]);
    }
    out->tracks = int(ka.size());
    if (out->tracks < opt.min_tracks) return false;
    out->mean_flow = float(flow_sum / double(ka.size()));
    if (out->mean_flow < opt.flow_lo || out->mean_flow > opt.flow_hi) return false;
    // Normalised coordinates handle per-frame intrinsics; the RANSAC threshold is scaled accordingly.
    std::vector<cv::Point2d> na, nb;
    for (size_t k = 0; k < ka.size(); ++k) {
      na.emplace_back((ka[k].x - a.K.cx) / a.K.fx, (ka[k].y - a.K.cy) / a.K.fy);
      nb.emplace_back((kb[k].x - b.K.cx) / b.K.fx, (kb[k].y - b.K.cy) / b.K.fy);
    }
    const double f = 0.5 * (a.K.fx + a.K.fy);
    cv::Mat mask;
    cv::Mat E = cv::findEssentialMat(na, nb, 1.0, cv::Point2d(0, 0), cv::USAC_MAGSAC, 0.999, opt.ransac_threshold_px / f, mask);
    if (E.empty() || E.rows != 3 || E.cols != 3) return false;  // several solutions stacked: ambiguous
    cv::Mat R, t;
    const int good = cv::recoverPose(E, na, nb, R, t, 1.0, cv::Point2d(0, 0), mask);
    out->inliers = good;
    if (good < opt.min_inliers || double(good) < opt.min_inlier_ratio * double(ka.size())) return false;
    Eigen::Matrix3d Re;
    Eigen::Vector3d te;
    for (int r = 0; r < 3; ++r) {
      te[r] = t.at<double>(r);
      for (int c = 0; c < 3; ++c) Re(r, c) = R.at<double>(r, c);
    }
    std::vector<double> ang;
    for (size_t k = 0; k < na.size(); ++k) {
      if (!mask.at<uchar>(int(k))) continue;
      const Eigen::Vector3d fa = (Re * Eigen::Vector3d(na[k].x, na[k].y, 1)).normalized();
      const Eigen::Vector3d fb = Eigen::Vector3d(nb[k].x, nb[k].y, 1).normalized();
      ang.push_back(std::acos(std::clamp(fa.dot(fb), -1.0, 1.0)) * 180.0 / 3.14159265358979323846);
    }
    if (ang.empty()) return false;
    std::nth_element(ang.begin(), ang.begin() + long(ang.size() / 2), ang.end());
    out->parallax_deg = ang[ang.size() / 2];
    if (out->parallax_deg < opt.min_parallax_deg) return false;
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Re;
    T.translation() = te.normalized();
    out->T_j_from_i = geo::PoseToVec7(T);
    return true;
  }
};

PairSelector::PairSelector(const PairSelectionOptions& options) : impl_(new Impl) {
  options.Validate();
  impl_->opt = options;
}
PairSelector::~PairSelector() = default;

std::vector<PairCandidate> PairSelector::AddFrame(const ImageU8& img, const Intrinsics& K) {
  Impl& I = *impl_;
  Impl::Frame f;
  f.index = I.next++;
  f.K = K;
  cv::Mat m(img.height, img.width, img.channels == 3 ? CV_8UC3 : CV_8UC1, const_cast<uint8_t*>(img.data.data()));
  if (img.channels == 3)
    cv::cvtColor(m, f.gray, cv::COLOR_RGB2GRAY);
  else
    f.gray = m.clone();
  cv::buildOpticalFlowPyramid(f.gray, f.pyramid, I.win, I.levels);
  cv::goodFeaturesToTrack(f.gray, f.corners, I.opt.max_corners, I.opt.corner_quality, I.opt.corner_min_distance);
  std::vector<PairCandidate> out;
  for (const auto& prev : I.frames) {
    PairCandidate c;
    if (I.Evaluate(prev, f, &c)) out.push_back(c);
  }
  I.frames.push_back(std::move(f));
  while (int(I.frames.size()) > I.opt.window) I.frames.pop_front();
  return out;
}

}  // namespace data
}  // namespace d3flow
