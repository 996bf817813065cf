// VoJobRunner: a small frame-to-frame visual odometry (ORB matches -> essential matrix, or PnP on the previous
// frame's depth in RGB-D mode) used by the service tests as a real JobRunner without the SLAM system's model.
// It is a test runner, not the product: `d3flow serve` runs server/slam_job_runner.h.
//
// Runner options (header.options): "throttle_ms" (sleep per frame, so tests can cancel / fill the queue / hit a
// deadline while a job runs; the sleep checks the cancel flag every 10 ms), "fail_at" (throw at that frame, to test
// FAILED jobs). Unknown keys -> InvalidArgument.
#pragma once

#include "server/job_runner.h"

namespace d3flow {
namespace server {
namespace testing {

class VoJobRunner : public JobRunner {
 public:
  std::string Name() const override { return "test-vo"; }
  bool Ready(std::string*) const override { return true; }
  JobOutcome Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) override;
};

}  // namespace testing
}  // namespace server
}  // namespace d3flow
