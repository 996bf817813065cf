// Feature VO baseline: ORB + essential matrix bootstrap + PnP against keyframe 3-D points. RunBaselineVo is the
// loop over the frames; each stage (detection, metric points, PnP, bootstrap, triangulation) is a function below.
#include "evaluator/baseline_vo.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "common/error.h"
#include "core/geometry/pose.h"

namespace d3flow {
namespace eval {

void BaselineVoOptions::Validate() const {
  D3FLOW_CHECK_OPTION(num_features >= 50, "BaselineVoOptions", "num_features", std::to_string(num_features));
  D3FLOW_CHECK_OPTION(ratio > 0 && ratio <= 1, "BaselineVoOptions", "ratio", std::to_string(ratio));
  D3FLOW_CHECK_OPTION(keyframe_parallax > 0 && keyframe_parallax < 1, "BaselineVoOptions", "keyframe_parallax", std::to_string(keyframe_parallax));
  D3FLOW_CHECK_OPTION(ransac_px > 0, "BaselineVoOptions", "ransac_px", std::to_string(ransac_px));
  D3FLOW_CHECK_OPTION(min_inliers >= 6, "BaselineVoOptions", "min_inliers", std::to_string(min_inliers));
}

namespace {

cv::Mat Gray(const data::ImageU8& im) {
  cv::Mat m(im.height, im.width, im.channels == 3 ? CV_8UC3 : CV_8UC1, const_cast<uint8_t*>(im.data.data()));
  cv::Mat g;
  if (im.channels == 3)
    cv::cvtColor(m, g, cv::COLOR_RGB2GRAY);
  else
    g = m.clone();
  return g;
}

struct Frame {
  std::vector<cv::KeyPoint> kp;
  cv::Mat desc;
};

struct Keyframe {
  Frame f;
  Eigen::Isometry3d T_cw = Eigen::Isometry3d::Identity();
  std::vector<int> point;               // per keypoint: index into points or -1
  std::vector<Eigen::Vector3d> points;  // world
};

// A keyframe at pose T_cw without 3-D points yet.
Keyframe NewKeyframe(const Frame& f, const Eigen::Isometry3d& T_cw) {
  Keyframe k{f, T_cw, {}, {}};
  k.point.assign(f.kp.size(), -1);
  return k;
}

std::vector<cv::DMatch> Match(const cv::Mat& a, const cv::Mat& b, double ratio) {
  std::vector<cv::DMatch> out;
  if (a.empty() || b.empty()) return out;
  cv::BFMatcher m(cv::NORM_HAMMING);
  std::vector<std::vector<cv::DMatch>> knn;
  m.knnMatch(a, b, knn, 2);
  for (const auto& k : knn)
    if (k.size() == 2 && k[0].distance < ratio * k[1].distance) out.push_back(k[0]);
    else if (k.size() == 1) out.push_back(k[0]);
  return out;
}

Eigen::Isometry3d FromRt(const cv::Mat& R, const cv::Mat& t) {
  Eigen::Matrix3d r;
  Eigen::Vector3d v;
  cv::cv2eigen(R, r);
  cv::cv2eigen(t, v);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = r;
  T.translation() = v;
  return T;
}

// ---- stages of RunBaselineVo -------------------------------------------------------------------------------

// The sequence can be run in the options' mode (throws InvalidArgument naming what is missing).
void CheckInput(const data::Sequence& seq, const BaselineVoOptions& o) {
  o.Validate();
  if (seq.num_frames <= 0) throw InvalidArgument("sequence " + seq.name + ": no frames (Sequence::num_frames = 0)");
  if (o.mode == slam::Mode::kStereo && (!seq.has_right() || !(seq.baseline > 0)))
    throw InvalidArgument("sequence " + seq.name + ": the stereo baseline VO needs right images and a baseline");
  if (o.mode == slam::Mode::kRgbd && !seq.has_depth())
    throw InvalidArgument("sequence " + seq.name + ": the rgbd baseline VO needs depth");
}

// ORB detector for the sequence's image size: small patches so that low-resolution images (160x120 in the tests)
// still yield features.
cv::Ptr<cv::ORB> MakeOrb(int image_width, int num_features) {
  const int patch = image_width < 400 ? 15 : 31;
  return cv::ORB::create(num_features, 1.2f, image_width < 400 ? 4 : 8, patch, 0, 2, cv::ORB::HARRIS_SCORE, patch, 10);
}

// Frame i's camera matrix (throws InvalidArgument for non-positive focal lengths or a non-finite centre).
cv::Matx33d CameraMatrix(const data::Sequence& seq, int64_t i) {
  const auto& Ki = seq.intrinsics[size_t(i)];
  if (!(Ki.fx > 0) || !(Ki.fy > 0) || !std::isfinite(Ki.cx) || !std::isfinite(Ki.cy))
    throw InvalidArgument("sequence " + seq.name + ", frame " + std::to_string(i) + ": bad intrinsics (fx fy cx cy)");
  return cv::Matx33d(Ki.fx, 0, Ki.cx, 0, Ki.fy, Ki.cy, 0, 0, 1);
}

Frame Detect(cv::ORB& orb, const cv::Mat& gray) {
  Frame f;
  orb.detectAndCompute(gray, cv::noArray(), f.kp, f.desc);
  return f;
}

// World point of pixel (x, y) at depth z seen from a camera at T_wc.
Eigen::Vector3d BackProject(const Eigen::Isometry3d& T_wc, const cv::Matx33d& K, double x, double y, double z) {
  return T_wc * Eigen::Vector3d((x - K(0, 2)) / K(0, 0) * z, (y - K(1, 2)) / K(1, 1) * z, z);
}

// Metric 3-D points of keyframe k (frame i) from the depth map (RGB-D) or the right image (stereo: row-aligned
// ORB matches, depth from the disparity and the baseline). Replaces k's points.
void MetricPoints(const data::Sequence& seq, const BaselineVoOptions& o, cv::ORB& orb, int64_t i,
                  const cv::Matx33d& K, Keyframe* k) {
  k->point.assign(k->f.kp.size(), -1);
  k->points.clear();
  const Eigen::Isometry3d Twc = k->T_cw.inverse();
  if (o.mode == slam::Mode::kRgbd) {
    const data::ImageF32 d = seq.Depth(int(i));
    for (size_t q = 0; q < k->f.kp.size(); ++q) {
      const auto& p = k->f.kp[q].pt;
      const int u = int(std::lround(p.x)), v = int(std::lround(p.y));
      if (u < 0 || v < 0 || u >= d.width || v >= d.height) continue;
      const double z = d.at(v, u);
      if (!(z > 0) || !std::isfinite(z)) continue;
      k->point[q] = int(k->points.size());
      k->points.push_back(BackProject(Twc, K, p.x, p.y, z));
    }
    return;
  }
  const Frame r = Detect(orb, Gray(seq.Right(int(i))));
  for (const auto& m : Match(k->f.desc, r.desc, o.ratio)) {
    const auto& pl = k->f.kp[size_t(m.queryIdx)].pt;
    const auto& pr = r.kp[size_t(m.trainIdx)].pt;
    const double disp = pl.x - pr.x;
    if (std::abs(pl.y - pr.y) > 1.5 || disp < 0.5) continue;
    const double z = K(0, 0) * seq.baseline / disp;
    k->point[size_t(m.queryIdx)] = int(k->points.size());
    k->points.push_back(BackProject(Twc, K, pl.x, pl.y, z));
  }
}

// Median image displacement of the matches between the keyframe and the frame (pixels; 0 without matches).
double MedianParallax(const Keyframe& kf, const Frame& f, const std::vector<cv::DMatch>& matches) {
  std::vector<double> par;
  for (const auto& m : matches) par.push_back(cv::norm(kf.f.kp[size_t(m.queryIdx)].pt - f.kp[size_t(m.trainIdx)].pt));
  std::nth_element(par.begin(), par.begin() + par.size() / 2, par.end());
  return par.empty() ? 0.0 : par[par.size() / 2];
}

// The matched points of the keyframe and the frame, in match order.
void MatchedPixels(const Keyframe& kf, const Frame& f, const std::vector<cv::DMatch>& matches,
                   std::vector<cv::Point2f>* a, std::vector<cv::Point2f>* b) {
  for (const auto& m : matches) {
    a->push_back(kf.f.kp[size_t(m.queryIdx)].pt);
    b->push_back(f.kp[size_t(m.trainIdx)].pt);
  }
}

// The frame's pose from PnP (RANSAC) on the keyframe's 3-D points it matched: false when fewer than min_inliers
// points or inliers (*T unchanged). *pnp_tried: there were enough matched 3-D points to try.
bool TrackPnp(const Keyframe& kf, const Frame& f, const std::vector<cv::DMatch>& matches, const cv::Matx33d& K,
              const BaselineVoOptions& o, bool* pnp_tried, Eigen::Isometry3d* T) {
  std::vector<cv::Point3f> obj;
  std::vector<cv::Point2f> img;
  for (const auto& m : matches) {
    const int p = kf.point[size_t(m.queryIdx)];
    if (p < 0) continue;
    const auto& X = kf.points[size_t(p)];
    obj.emplace_back(float(X.x()), float(X.y()), float(X.z()));
    img.push_back(f.kp[size_t(m.trainIdx)].pt);
  }
  *pnp_tried = int(obj.size()) >= o.min_inliers;
  if (!*pnp_tried) return false;
  cv::Mat rvec, tvec, R;
  std::vector<int> inl;
  if (!cv::solvePnPRansac(obj, img, K, cv::noArray(), rvec, tvec, false, 200, float(o.ransac_px), 0.999, inl) ||
      int(inl.size()) < o.min_inliers)
    return false;
  cv::Rodrigues(rvec, R);
  *T = FromRt(R, tvec);
  return true;
}

// Monocular bootstrap: the frame's pose relative to the keyframe from the essential matrix (RANSAC) and
// recoverPose, unit baseline. False (*T unchanged) when the essential matrix fails or has too few inliers.
bool Bootstrap(const Keyframe& kf, const Frame& f, const std::vector<cv::DMatch>& matches, const cv::Matx33d& K,
               const BaselineVoOptions& o, Eigen::Isometry3d* T) {
  std::vector<cv::Point2f> a, b;
  MatchedPixels(kf, f, matches, &a, &b);
  cv::Mat mask, R, t;
  cv::Mat E = cv::findEssentialMat(a, b, K, cv::RANSAC, 0.999, o.ransac_px, mask);
  if (E.empty() || E.rows != 3 || cv::recoverPose(E, a, b, K, R, t, mask) < o.min_inliers) return false;
  *T = FromRt(R, t) * kf.T_cw;
  return true;
}

// Monocular keyframe points: the matches between the old keyframe and the new one (frame f at T) triangulated,
// kept when in front of both cameras and reprojecting within 2 ransac_px into the new keyframe.
void Triangulate(const Keyframe& kf, const std::vector<cv::DMatch>& matches, const cv::Matx33d& K,
                 const BaselineVoOptions& o, Keyframe* nk) {
  const Eigen::Isometry3d& T = nk->T_cw;
  cv::Mat P1(3, 4, CV_64F), P2(3, 4, CV_64F);
  Eigen::Matrix<double, 3, 4> A = kf.T_cw.matrix().topRows(3), B = T.matrix().topRows(3);
  cv::eigen2cv(Eigen::Matrix<double, 3, 4>(Eigen::Map<const Eigen::Matrix3d>(K.val).transpose() * A), P1);
  cv::eigen2cv(Eigen::Matrix<double, 3, 4>(Eigen::Map<const Eigen::Matrix3d>(K.val).transpose() * B), P2);
  std::vector<cv::Point2f> a, b;
  MatchedPixels(kf, nk->f, matches, &a, &b);
  if (a.empty()) return;
  cv::Mat X;
  cv::triangulatePoints(P1, P2, a, b, X);
  X.convertTo(X, CV_64F);
  for (int c = 0; c < X.cols; ++c) {
    const double wgt = X.at<double>(3, c);
    if (std::abs(wgt) < 1e-12) continue;
    const Eigen::Vector3d Xw(X.at<double>(0, c) / wgt, X.at<double>(1, c) / wgt, X.at<double>(2, c) / wgt);
    const Eigen::Vector3d ca = kf.T_cw * Xw, cb = T * Xw;
    if (ca.z() <= 0 || cb.z() <= 0) continue;
    const Eigen::Vector3d pb = Eigen::Map<const Eigen::Matrix3d>(K.val).transpose() * cb;
    if (std::hypot(pb.x() / pb.z() - b[size_t(c)].x, pb.y() / pb.z() - b[size_t(c)].y) > 2 * o.ransac_px) continue;
    const int q = matches[size_t(c)].trainIdx;
    nk->point[size_t(q)] = int(nk->points.size());
    nk->points.push_back(Xw);
  }
}

// Replaces the keyframe by nk when nk has at least min_inliers 3-D points (counted in res->keyframes).
void AcceptKeyframe(Keyframe nk, const BaselineVoOptions& o, Keyframe* kf, BaselineVoResult* res) {
  if (int(nk.points.size()) < o.min_inliers) return;
  *kf = std::move(nk);
  ++res->keyframes;
}

}  // namespace

BaselineVoResult RunBaselineVo(const data::Sequence& seq, const BaselineVoOptions& o, std::vector<int64_t> ids) {
  CheckInput(seq, o);
  if (ids.empty())
    for (int64_t i = 0; i < seq.num_frames; ++i) ids.push_back(i);
  const auto t0 = std::chrono::steady_clock::now();
  cv::Ptr<cv::ORB> orb = MakeOrb(seq.width, o.num_features);
  const double kf_parallax = o.keyframe_parallax * seq.width;
  const bool mono = o.mode == slam::Mode::kMono;
  BaselineVoResult res;
  Keyframe kf;
  bool have_kf = false;
  Eigen::Isometry3d last = Eigen::Isometry3d::Identity();

  for (int64_t i : ids) {
    const cv::Matx33d K = CameraMatrix(seq, i);
    const Frame f = Detect(*orb, Gray(seq.Left(int(i))));
    Eigen::Isometry3d T = last;
    if (!have_kf) {
      kf = NewKeyframe(f, T);
      if (!mono) MetricPoints(seq, o, *orb, i, K, &kf);
      have_kf = true;
      ++res.keyframes;
    } else {
      const auto matches = Match(kf.f.desc, f.desc, o.ratio);
      const double parallax = MedianParallax(kf, f, matches);
      bool pnp_tried = false;
      bool ok = TrackPnp(kf, f, matches, K, o, &pnp_tried, &T);
      if (!pnp_tried && mono && kf.points.empty() && parallax > kf_parallax && int(matches.size()) >= o.min_inliers)
        ok = Bootstrap(kf, f, matches, K, o, &T);
      if (!ok && !(mono && kf.points.empty())) ++res.lost_frames;
      if (!ok && !mono) {  // re-anchor on the current frame at the last pose
        Keyframe nk{f, T, {}, {}};
        MetricPoints(seq, o, *orb, i, K, &nk);
        AcceptKeyframe(std::move(nk), o, &kf, &res);
      }
      if (ok && parallax > kf_parallax) {
        Keyframe nk = NewKeyframe(f, T);
        if (!mono)
          MetricPoints(seq, o, *orb, i, K, &nk);
        else
          Triangulate(kf, matches, K, o, &nk);
        AcceptKeyframe(std::move(nk), o, &kf, &res);
      }
    }
    last = T;
    res.frame_index.push_back(i);
    res.timestamps.push_back(seq.timestamps[size_t(i)]);
    res.poses_cw.push_back(geo::PoseToVec7(T));
  }
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace eval
}  // namespace d3flow
