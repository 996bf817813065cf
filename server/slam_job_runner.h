// SlamJobRunner: the product JobRunner -- runs the SLAM runner of evaluator/slam_runner.h (eval::RunSequence, the
// same call `d3flow eval` makes on a dataset) on an uploaded sequence and returns its trajectory, ATE/RPE and
// point cloud.
#pragma once

#include <map>
#include <string>

#include "server/job_runner.h"

namespace d3flow {
namespace server {

// Server-wide settings (`d3flow serve --weights/--device/--preset/--runner-option k=v`):
//   weights (checkpoint path; "" = the SLAM runner's default, an untrained network), droid_weights (0|1),
//   device (cpu | cuda | cuda:N), preset (demo | tum | euroc | tartanair | eth3d), oracle (0|1: ground-truth
//   correspondences instead of the network -- for tests and upper bounds only, reported as such), net_dtype
//   (float32 | float16 | bfloat16: SlamOptions::net_dtype, the network converted once to that dtype; float16 on
//   CUDA only; bfloat16 is ~1.9x faster on a CPU with AVX512-BF16, docs/model.md §6).
// Job options (header.options): preset, stride, max_frames, height, width (working resolution), max_keyframes
// (frame buffer slots, SlamOptions::max_keyframes). Unknown keys -> InvalidArgument naming them.
// Out of memory in the SLAM (c10::OutOfMemoryError / the CPU allocator's error / std::bad_alloc, see
// ops::IsOutOfMemory) -> ServiceError RESOURCE_EXHAUSTED (OutOfMemoryError of server/status.h) after the CUDA
// cache is emptied; the job fails, the next one runs.
class SlamJobRunner : public JobRunner {
 public:
  explicit SlamJobRunner(const std::map<std::string, std::string>& settings);
  std::string Name() const override;
  bool Ready(std::string* why) const override;
  JobOutcome Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) override;

 private:
  std::map<std::string, std::string> settings_;
  std::string weights_, device_ = "cpu", preset_, variant_ = "auto", net_dtype_ = "auto";
  bool droid_weights_ = false, oracle_ = false;
};

}  // namespace server
}  // namespace d3flow
