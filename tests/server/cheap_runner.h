// CheapJobRunner: a test JobRunner that costs almost nothing per frame -- it decodes each uploaded frame (the
// real decode path) and "estimates" the ground-truth pose (identity without GT) -- so concurrency and sanitizer
// tests run many jobs in seconds. Option "throttle_ms": sleep per frame (checking the cancel flag every 5 ms),
// to hold a worker busy. Reports the poses so far with every frame. Not a SLAM; for tests only.
#pragma once

#include <chrono>
#include <thread>

#include "common/error.h"
#include "core/geometry/pose.h"
#include "server/job_runner.h"

namespace d3flow {
namespace server {
namespace testing {

class CheapJobRunner : public JobRunner {
 public:
  std::string Name() const override { return "test-cheap"; }
  bool Ready(std::string*) const override { return true; }
  JobOutcome Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) override {
    int throttle_ms = 0;
    for (const auto& kv : job.options) {
      if (kv.first != "throttle_ms") throw InvalidArgument("options." + kv.first + ": unknown option of test-cheap");
      throttle_ms = std::stoi(kv.second);
    }
    const data::Sequence& seq = job.sequence;
    JobProgress p;
    p.frames_total = seq.num_frames;
    p.stage = "cheap";
    for (int i = 0; i < seq.num_frames; ++i) {
      for (int slept = 0; slept < throttle_ms; slept += 5) {
        if (cancel) throw JobCancelled();
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
      }
      if (cancel) throw JobCancelled();
      const data::ImageU8 img = seq.Left(i);
      if (img.width != seq.width || img.height != seq.height) throw std::runtime_error("test-cheap: frame size");
      Eigen::Matrix4d T_wc = Eigen::Matrix4d::Identity();
      if (seq.has_gt_poses()) T_wc = geo::PoseFromVec7(seq.gt_poses[size_t(i)]).inverse().matrix();
      p.poses.timestamps.push_back(seq.timestamps[size_t(i)]);
      p.poses.poses.push_back(T_wc);
      p.frames_processed = i + 1;
      if (progress) progress(p);
    }
    JobOutcome out;
    out.trajectory = p.poses;
    EvaluateOutcome(job, &out);
    return out;
  }
};

}  // namespace testing
}  // namespace server
}  // namespace d3flow
