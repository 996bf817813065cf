// Feature VO baseline: ORB + essential matrix bootstrap + PnP against keyframe 3-D points.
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

}  // namespace

BaselineVoResult RunBaselineVo(const data::Sequence& seq, const BaselineVoOptions& o, std::vector<int64_t> ids) {
  o.Validate();
  if (seq.num_frames <= 0) throw InvalidArgument("sequence " + seq.name + ": no frames (Sequence::num_frames = 0)");
  if (o.mode == slam::Mode::kStereo && (!seq.has_right() || !(seq.baseline > 0)))
    throw InvalidArgument("sequence " + seq.name + ": the stereo baseline VO needs right images and a baseline");
  if (o.mode == slam::Mode::kRgbd && !seq.has_depth())
    throw InvalidArgument("sequence " + seq.name + ": the rgbd baseline VO needs depth");
  if (ids.empty())
    for (int64_t i = 0; i < seq.num_frames; ++i) ids.push_back(i);
  const auto t0 = std::chrono::steady_clock::now();
  // Small patches so that low-resolution images (160x120 in the tests) still yield features.
  const int patch = seq.width < 400 ? 15 : 31;
  auto orb = cv::ORB::create(o.num_features, 1.2f, seq.width < 400 ? 4 : 8, patch, 0, 2, cv::ORB::HARRIS_SCORE, patch, 10);
  const double kf_parallax = o.keyframe_parallax * seq.width;
  BaselineVoResult res;
  Keyframe kf;
  bool have_kf = false;
  Eigen::Isometry3d last = Eigen::Isometry3d::Identity();

  auto detect = [&](const cv::Mat& g) {
    Frame f;
    orb->detectAndCompute(g, cv::noArray(), f.kp, f.desc);
    return f;
  };
  // Metric 3-D points for a keyframe from the right image or the depth map (stereo / RGB-D).
  auto metric_points = [&](int64_t i, Keyframe* k, const cv::Matx33d& K) {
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
        k->points.push_back(Twc * Eigen::Vector3d((p.x - K(0, 2)) / K(0, 0) * z, (p.y - K(1, 2)) / K(1, 1) * z, z));
      }
    } else {
      Frame r = detect(Gray(seq.Right(int(i))));
      for (const auto& m : Match(k->f.desc, r.desc, o.ratio)) {
        const auto& pl = k->f.kp[size_t(m.queryIdx)].pt;
        const auto& pr = r.kp[size_t(m.trainIdx)].pt;
        const double disp = pl.x - pr.x;
        if (std::abs(pl.y - pr.y) > 1.5 || disp < 0.5) continue;
        const double z = K(0, 0) * seq.baseline / disp;
        k->point[size_t(m.queryIdx)] = int(k->points.size());
        k->points.push_back(Twc * Eigen::Vector3d((pl.x - K(0, 2)) / K(0, 0) * z, (pl.y - K(1, 2)) / K(1, 1) * z, z));
      }
    }
  };

  for (int64_t i : ids) {
    const auto& Ki = seq.intrinsics[size_t(i)];
    if (!(Ki.fx > 0) || !(Ki.fy > 0) || !std::isfinite(Ki.cx) || !std::isfinite(Ki.cy))
      throw InvalidArgument("sequence " + seq.name + ", frame " + std::to_string(i) + ": bad intrinsics (fx fy cx cy)");
    const cv::Matx33d K(Ki.fx, 0, Ki.cx, 0, Ki.fy, Ki.cy, 0, 0, 1);
    Frame f = detect(Gray(seq.Left(int(i))));
    Eigen::Isometry3d T = last;
    if (!have_kf) {
      kf = Keyframe{f, T, {}, {}};
      kf.point.assign(f.kp.size(), -1);
      if (o.mode != slam::Mode::kMono) metric_points(i, &kf, K);
      have_kf = true;
      ++res.keyframes;
    } else {
      auto matches = Match(kf.f.desc, f.desc, o.ratio);
      std::vector<double> par;
      for (const auto& m : matches) par.push_back(cv::norm(kf.f.kp[size_t(m.queryIdx)].pt - f.kp[size_t(m.trainIdx)].pt));
      std::nth_element(par.begin(), par.begin() + par.size() / 2, par.end());
      const double parallax = par.empty() ? 0.0 : par[par.size() / 2];
      std::vector<cv::Point3f> obj;
      std::vector<cv::Point2f> img;
      for (const auto& m : matches) {
        const int p = kf.point[size_t(m.queryIdx)];
        if (p < 0) continue;
        const auto& X = kf.points[size_t(p)];
        obj.emplace_back(float(X.x()), float(X.y()), float(X.z()));
        img.push_back(f.kp[size_t(m.trainIdx)].pt);
      }
      bool ok = false;
      if (int(obj.size()) >= o.min_inliers) {
        cv::Mat rvec, tvec, R;
        std::vector<int> inl;
        if (cv::solvePnPRansac(obj, img, K, cv::noArray(), rvec, tvec, false, 200, float(o.ransac_px), 0.999, inl) &&
            int(inl.size()) >= o.min_inliers) {
          cv::Rodrigues(rvec, R);
          T = FromRt(R, tvec);
          ok = true;
        }
      } else if (o.mode == slam::Mode::kMono && kf.points.empty() && parallax > kf_parallax &&
                 int(matches.size()) >= o.min_inliers) {
        // Bootstrap: relative pose from the essential matrix with unit baseline.
        std::vector<cv::Point2f> a, b;
        for (const auto& m : matches) {
          a.push_back(kf.f.kp[size_t(m.queryIdx)].pt);
          b.push_back(f.kp[size_t(m.trainIdx)].pt);
        }
        cv::Mat mask, R, t;
        cv::Mat E = cv::findEssentialMat(a, b, K, cv::RANSAC, 0.999, o.ransac_px, mask);
        if (!E.empty() && E.rows == 3 && cv::recoverPose(E, a, b, K, R, t, mask) >= o.min_inliers) {
          T = FromRt(R, t) * kf.T_cw;
          ok = true;
        }
      }
      if (!ok && !(o.mode == slam::Mode::kMono && kf.points.empty())) ++res.lost_frames;
      if (!ok && o.mode != slam::Mode::kMono) {  // re-anchor on the current frame at the last pose
        Keyframe nk{f, T, {}, {}};
        metric_points(i, &nk, K);
        if (int(nk.points.size()) >= o.min_inliers) {
          kf = std::move(nk);
          ++res.keyframes;
        }
      }
      if (ok && parallax > kf_parallax) {
        Keyframe nk{f, T, {}, {}};
        nk.point.assign(f.kp.size(), -1);
        if (o.mode != slam::Mode::kMono) {
          metric_points(i, &nk, K);
        } else {
          // Triangulate the matches between the old and the new keyframe.
          cv::Mat P1(3, 4, CV_64F), P2(3, 4, CV_64F);
          Eigen::Matrix<double, 3, 4> A = kf.T_cw.matrix().topRows(3), B = T.matrix().topRows(3);
          cv::eigen2cv(Eigen::Matrix<double, 3, 4>(Eigen::Map<const Eigen::Matrix3d>(K.val).transpose() * A), P1);
          cv::eigen2cv(Eigen::Matrix<double, 3, 4>(Eigen::Map<const Eigen::Matrix3d>(K.val).transpose() * B), P2);
          std::vector<cv::Point2f> a, b;
          std::vector<int> qi;
          for (const auto& m : matches) {
            a.push_back(kf.f.kp[size_t(m.queryIdx)].pt);
            b.push_back(f.kp[size_t(m.trainIdx)].pt);
            qi.push_back(m.trainIdx);
          }
          if (!a.empty()) {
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
              if (std::hypot(pb.x() / pb.z() - b[size_t(c)].x, pb.y() / pb.z() - b[size_t(c)].y) > 2 * o.ransac_px)
                continue;
              nk.point[size_t(qi[size_t(c)])] = int(nk.points.size());
              nk.points.push_back(Xw);
            }
          }
        }
        if (int(nk.points.size()) >= o.min_inliers) {
          kf = std::move(nk);
          ++res.keyframes;
        }
      }
    }
    last = T;
    res.frame_index.push_back(i);
    res.timestamps.push_back(seq.timestamps[size_t(i)]);
    const geo::Pose7 p = geo::PoseToVec7(T);
    res.poses_cw.push_back({p[0], p[1], p[2], p[3], p[4], p[5], p[6]});
  }
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return res;
}

}  // namespace eval
}  // namespace d3flow
