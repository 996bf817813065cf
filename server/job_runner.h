// JobRunner: what a server worker calls to run one evaluation job (SLAM on an uploaded sequence + ATE/RPE).
// The server owns queueing, limits, cancellation and deadlines; a runner only has to honour `cancel` (checked at
// least once per frame) and report progress. The product runner is SlamJobRunner (server/slam_job_runner.h, the
// SLAM runner of evaluator/); tests use a small visual-odometry runner of their own (tests/server/).
#pragma once

#include <atomic>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/slam/mode.h"
#include "dataloader/sequence.h"
#include "evaluator/evaluate.h"
#include "evaluator/trajectory.h"

namespace d3flow {
namespace server {

// One job as the runner sees it. `sequence` decodes the uploaded frames lazily (load_left, and load_right /
// load_depth for stereo / rgbd); its gt_poses are T_cw (world -> camera, OpenCV axes) when ground truth came
// with the upload.
struct JobSpec {
  std::string id;
  slam::Mode mode = slam::Mode::kMono;
  data::Sequence sequence;
  std::map<std::string, std::string> options;  // runner options from the header (free-form, runner validates)
  eval::TrajectoryEvalOptions eval;            // used when the sequence has ground truth
};

// Progress of a running job. poses: the estimate so far, T_wc (camera -> world) for frames 0..size-1 (may be
// re-optimised between reports).
struct JobProgress {
  int frames_processed = 0;
  int frames_total = 0;
  int keyframes = 0;
  double fps = 0;
  std::string stage;
  eval::Trajectory poses;
};

struct JobOutcome {
  eval::Trajectory trajectory;  // one T_wc per frame, timestamps from the sequence
  bool evaluated = false;       // ground truth present and evaluated
  eval::EvalReport report;      // valid when evaluated
  double run_seconds = 0;
  std::string point_cloud_ply;  // optional: a PLY file's bytes (keyframe points), returned by GetResult
  std::string evaluation_note;  // why !evaluated (e.g. a degenerate trajectory cannot be aligned)
};

// Thrown by a runner that stopped because `cancel` was set.
class JobCancelled : public std::runtime_error {
 public:
  JobCancelled() : std::runtime_error("job cancelled") {}
};

using ProgressFn = std::function<void(const JobProgress&)>;

class JobRunner {
 public:
  virtual ~JobRunner() = default;
  // A short name for logs and /metrics-free diagnostics, e.g. "d3flow-slam".
  virtual std::string Name() const = 0;
  // False (with a reason) when the runner cannot run jobs (no model weights): Submit then answers UNAVAILABLE.
  virtual bool Ready(std::string* why) const = 0;
  // Runs the job. Called from worker threads, several at once (one per worker). Throws JobCancelled when
  // `cancel` became true, d3flow::InvalidArgument for bad job options (-> FAILED, INVALID_ARGUMENT), a ServiceError
  // (-> FAILED with its code; out of memory: RESOURCE_EXHAUSTED, server/status.h OutOfMemoryError), std::bad_alloc
  // (-> FAILED, RESOURCE_EXHAUSTED), anything else -> FAILED, INTERNAL.
  virtual JobOutcome Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) = 0;
};

// Evaluates out->trajectory against the sequence's ground truth with job.eval (eval::EvaluateEstimate, the call
// `d3flow eval` makes), so every runner reports the same metrics: sets out->report / evaluated, or
// evaluation_note when there is no GT or the evaluation fails (the job still succeeds: the trajectory is the
// result).
void EvaluateOutcome(const JobSpec& job, JobOutcome* out);

// The product runner (server/slam_job_runner.h) built from `d3flow serve` settings (e.g. "weights", "device").
// Returns null with *why set when this build has no SLAM runner (the server then answers UNAVAILABLE).
std::shared_ptr<JobRunner> MakeSlamJobRunner(const std::map<std::string, std::string>& settings, std::string* why);

}  // namespace server
}  // namespace d3flow
