// VoJobRunner of builds without OpenCV (the GPU machine's): no ORB, so the "odometry" is the ground-truth motion
// between frames (identity without ground truth), with the same options (throttle_ms, fail_at), the same per-frame
// decode of every uploaded image and the same progress reports as the ORB runner of tests/server/vo_runner.cc.
// The service tests only check what the service does with a runner's output, not the runner's accuracy.
#include <chrono>
#include <thread>

#include "common/error.h"
#include "core/geometry/pose.h"
#include "tests/server/vo_runner.h"

namespace d3flow {
namespace server {
namespace testing {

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
  for (int i = 0; i < seq.num_frames; ++i) {
    for (int slept = 0; slept < throttle_ms; slept += 10) {
      if (cancel) throw JobCancelled();
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(10, throttle_ms - slept)));
    }
    if (cancel) throw JobCancelled();
    if (i == fail_at) throw std::runtime_error("test-vo: failing at frame " + std::to_string(i) + " as asked");
    const data::ImageU8 img = seq.Left(i);
    if (img.width != seq.width || img.height != seq.height) throw std::runtime_error("test-vo: frame size");
    if (job.mode == slam::Mode::kRgbd) (void)seq.Depth(i);
    Eigen::Matrix4d T_wc = Eigen::Matrix4d::Identity();
    if (seq.has_gt_poses()) T_wc = geo::PoseFromVec7(seq.gt_poses[size_t(i)]).inverse().matrix();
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
