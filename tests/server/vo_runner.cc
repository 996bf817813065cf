// VoJobRunner: ORB + essential matrix / PnP odometry with a constant-velocity fallback.
#include "tests/server/vo_runner.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <chrono>
#include <thread>

#include "common/error.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

cv::Mat Gray(const data::ImageU8& rgb) {
  cv::Mat m(rgb.height, rgb.width, CV_8UC3, const_cast<uint8_t*>(rgb.data.data()));
  cv::Mat g;
  cv::cvtColor(m, g, cv::COLOR_RGB2GRAY);
  return g;
}

// Relative motion T_cur_prev (previous camera -> current camera); false when it cannot be estimated.
bool EstimateMotion(const cv::Mat& g0, const cv::Mat& g1, const data::Intrinsics& K, const data::ImageF32* depth0,
                    Eigen::Matrix4d* T_10) {
  // Small pyramid and borders so that test-sized images (>= 64 px) still give features.
  auto orb = cv::ORB::create(800, 1.2f, 3, 15, 0, 2, cv::ORB::HARRIS_SCORE, 15, 10);
  std::vector<cv::KeyPoint> k0, k1;
  cv::Mat d0, d1;
  orb->detectAndCompute(g0, cv::noArray(), k0, d0);
  orb->detectAndCompute(g1, cv::noArray(), k1, d1);
  if (d0.empty() || d1.empty()) return false;
  cv::BFMatcher matcher(cv::NORM_HAMMING, true);
  std::vector<cv::DMatch> matches;
  matcher.match(d0, d1, matches);
  if (matches.size() < 12) return false;
  const cv::Mat Kc = (cv::Mat_<double>(3, 3) << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1);
  cv::Mat R, t;
  if (depth0) {
    std::vector<cv::Point3f> p3;
    std::vector<cv::Point2f> p2;
    for (const auto& m : matches) {
      const cv::Point2f a = k0[size_t(m.queryIdx)].pt;
      const float z = depth0->at(int(a.y), int(a.x));
      if (!(z > 0)) continue;
      p3.emplace_back(float((a.x - K.cx) / K.fx * z), float((a.y - K.cy) / K.fy * z), z);
      p2.push_back(k1[size_t(m.trainIdx)].pt);
    }
    if (p3.size() < 8) return false;
    cv::Mat rvec;
    if (!cv::solvePnPRansac(p3, p2, Kc, cv::noArray(), rvec, t)) return false;
    cv::Rodrigues(rvec, R);
  } else {
    std::vector<cv::Point2f> a, b;
    for (const auto& m : matches) {
      a.push_back(k0[size_t(m.queryIdx)].pt);
      b.push_back(k1[size_t(m.trainIdx)].pt);
    }
    cv::Mat inliers;
    const cv::Mat E = cv::findEssentialMat(a, b, Kc, cv::RANSAC, 0.999, 1.0, inliers);
    if (E.rows != 3 || E.cols != 3) return false;
    if (cv::recoverPose(E, a, b, Kc, R, t, inliers) < 8) return false;
  }
  Eigen::Matrix3d Re;
  Eigen::Vector3d te;
  cv::cv2eigen(R, Re);
  cv::cv2eigen(t, te);
  *T_10 = Eigen::Matrix4d::Identity();
  T_10->block<3, 3>(0, 0) = Re;
  T_10->block<3, 1>(0, 3) = te;
  return true;
}

}  // namespace

JobOutcome VoJobRunner::Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) {
  int throttle_ms = 0, fail_at = -1;
  for (const auto& kv : job.options) {
    if (kv.first == "throttle_ms")
      throttle_ms = std::stoi(kv.second);
    else if (kv.first == "fail_at")
      fail_at = std::stoi(kv.second);
    else
      throw InvalidArgument("options." + kv.first + ": unknown option of the test-vo runner");
  }
  const data::Sequence& seq = job.sequence;
  const auto t0 = std::chrono::steady_clock::now();
  JobProgress p;
  p.frames_total = seq.num_frames;
  p.stage = "odometry";
  Eigen::Matrix4d T_wc = Eigen::Matrix4d::Identity();
  Eigen::Matrix4d last_motion = Eigen::Matrix4d::Identity();  // T_cur_prev
  cv::Mat prev;
  data::ImageF32 prev_depth;
  for (int i = 0; i < seq.num_frames; ++i) {
    for (int slept = 0; slept < throttle_ms; slept += 10) {
      if (cancel) throw JobCancelled();
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(10, throttle_ms - slept)));
    }
    if (cancel) throw JobCancelled();
    if (i == fail_at) throw std::runtime_error("test-vo: failing at frame " + std::to_string(i) + " as asked");
    cv::Mat g = Gray(seq.Left(i));
    data::ImageF32 depth;
    if (job.mode == slam::Mode::kRgbd) depth = seq.Depth(i);
    if (i > 0) {
      Eigen::Matrix4d T_10;
      if (EstimateMotion(prev, g, seq.intrinsics[size_t(i)], job.mode == slam::Mode::kRgbd ? &prev_depth : nullptr,
                         &T_10)) {
        last_motion = T_10;
      }
      T_wc = T_wc * last_motion.inverse();
    }
    prev = g;
    prev_depth = std::move(depth);
    p.poses.timestamps.push_back(seq.timestamps[size_t(i)]);
    p.poses.poses.push_back(T_wc);
    p.frames_processed = i + 1;
    p.keyframes = i + 1;
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    p.fps = s > 0 ? (i + 1) / s : 0;
    if (progress) progress(p);
  }
  JobOutcome out;
  out.trajectory = p.poses;
  EvaluateOutcome(job, &out);
  out.run_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

}  // namespace testing
}  // namespace server
}  // namespace d3flow
