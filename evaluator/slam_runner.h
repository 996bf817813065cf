// Runs the SLAM on a data::Sequence and evaluates it against ground truth with the evaluator's APE/RPE
// (Sim(3) alignment for monocular runs, SE(3) for stereo / RGB-D), and converts its outputs (TUM trajectory
// camera -> world, keyframe depths, masks, point cloud) for the report writers.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/slam/slam.h"
#include "dataloader/sequence.h"
#include "evaluator/evaluate.h"
#include "evaluator/trajectory.h"

namespace d3flow {
namespace net {
struct CheckpointMeta;
}  // namespace net
namespace eval {

struct SlamRunOptions {
  slam::SlamOptions slam;        // mode, thresholds (apply a preset first), device
  bool oracle = false;           // ground-truth correspondences instead of the network (tests, upper bounds)
  bool oracle_mask = true;       // oracle: weight by the GT dynamic mask when the sequence has one
  std::string weights;           // D3FlowNet checkpoint (ours, or a DROID state dict with droid_weights)
  bool droid_weights = false;
  uint64_t init_seed = 0;        // torch seed for the network's initialisation before weights load: runs without
                                 // weights (and the D3Flow heads with DROID weights) are reproducible
  bool weights_filter_thresh = true;  // use the motion-filter threshold stored with the weights, when they have one
                                      // (set false when the caller chose slam.filter_thresh explicitly)
  bool weights_keyframe_thresh = true;  // likewise slam.keyframe_thresh (CheckpointMeta::keyframe_thresh)
  bool weights_motion_damping = true;   // likewise slam.motion_damping (CheckpointMeta::motion_damping)
  int64_t height = 0, width = 0; // working resolution (multiple of 8); 0 = the sequence's rounded down to 8
  int64_t max_frames = 0;        // 0 = all
  int64_t stride = 1;            // use every stride-th frame, >= 1
  double rpe_delta = 1.0;        // RPE over this many (used) frames
  // What the weights must be: "auto" (whatever the checkpoint says: SF-ablation weights run without the dynamic
  // branch), "full" / "df" (weights with the dynamic branch), "sf" (static-flow-only weights). A mismatch is an
  // InvalidArgument naming the file and what it holds (`d3flow eval --variant`, `d3flow serve --variant`).
  std::string variant = "auto";
  // eta of the mask weighting w_d = sigmoid(w - (1 - M_d) eta) at inference: -1 (default) = the network's (paper: 10),
  // >= 0 replaces it, 0 = the BA ignores the dynamic mask (a diagnostic: does a wrong mask hold the poses back?);
  // other negative values are refused. `d3flow eval --eta-mask`.
  double eta_mask = -1;
  // Throws InvalidArgument naming the field.
  void Validate() const;
};

struct SequenceRun {
  std::string name;
  std::string method;            // "d3flow-net" / "oracle (...)"
  slam::SlamResult result;
  Trajectory estimate;           // T_wc per tracked frame (the SLAM's scale), timestamps in seconds
  Trajectory ground_truth;       // T_wc of the same frames (empty without GT)
  bool evaluated = false;
  EvalReport report;             // when evaluated
  double ate_rmse = 0, rpe_trans = 0, rpe_rot_deg = 0, path_length = 0;
  double filter_thresh = 0;      // the motion-filter threshold the run used
  double keyframe_thresh = 0;    // the keyframe-removal threshold the run used
  double motion_damping = 0;     // the new-keyframe motion model the run used
  double seconds = 0, fps = 0;   // SLAM wall time (track + backend + filler) and frames / s
  std::string note;              // e.g. why it was not evaluated
};

using RunProgressFn = std::function<void(const slam::SlamProgress&)>;

// Throws InvalidArgument for an empty sequence, images of different sizes, bad intrinsics or timestamps (the
// message names the frame and field), IoError for unreadable frames, slam::Cancelled on stop.
// Checks a --device string before anything runs: "cpu", "cuda" or "cuda:N" and, for CUDA, that this LibTorch has
// CUDA and that the GPU is visible. Throws InvalidArgument with what to do ("no CUDA GPU is visible ...").
void CheckDevice(const std::string& device);
// Loads `weights` (a d3flow checkpoint) and checks it against `variant` as RunSequence does (nothing for "auto" or
// no weights): lets `d3flow serve` refuse wrong weights at start rather than fail every job.
void CheckWeights(const std::string& weights, const std::string& variant);

SequenceRun RunSequence(const data::Sequence& seq, const SlamRunOptions& options, const RunProgressFn& progress = {},
                        const std::atomic<bool>* stop = nullptr);

// Builds the SLAM's update operator for the options (oracle or network; throws InvalidArgument / IoError). meta
// (optional) receives what our checkpoint records besides its tensors (left default for the oracle / DROID weights).
// The SLAM settings recorded with the weights (`d3flow export --filter-thresh / --keyframe-thresh /
// --motion-damping`) written into options->slam where options allow it (weights_filter_thresh, ...; a caller that
// set a field explicitly turns its flag off) and the weights have one. Every run with weights goes through here
// (RunSequence, `d3flow bench-slam --keyframe-every 0`). Returns what the run uses and where each value came from,
// e.g. "filter 0.3 (weights), keyframe_thresh 1 (weights), motion_damping 0.5 (weights)"; "(given)" is a value the
// caller chose, "(default)" one neither chose nor recorded.
std::string ApplyRecordedSettings(const net::CheckpointMeta& meta, SlamRunOptions* options);

std::shared_ptr<slam::UpdateOperator> MakeOperator(const data::Sequence& seq, const SlamRunOptions& options,
                                                   int64_t height, int64_t width, net::CheckpointMeta* meta = nullptr);

// The working resolution for a sequence (options.height/width or the sequence's size rounded down to 8).
void WorkingResolution(const data::Sequence& seq, const SlamRunOptions& options, int64_t* h, int64_t* w);

// Frame i of the sequence at the working resolution (bilinear resize, intrinsics scaled).
slam::FrameInput LoadFrame(const data::Sequence& seq, int64_t i, int64_t h, int64_t w, slam::Mode mode);

// Evaluates run->estimate against run->ground_truth (EvaluateEstimate with SlamEvalOptions(mode, rpe_delta)):
// fills report, the ATE / RPE numbers and path_length, or note (no ground truth, fewer than 3 poses, ...).
void EvaluateRun(SequenceRun* run, slam::Mode mode, double rpe_delta);

// The SLAM's estimate as a camera -> world trajectory: T_wc per tracked frame, in the SLAM's scale.
Trajectory EstimateTrajectory(const slam::SlamResult& result);

// GT camera -> world trajectory of a sequence's frames `ids` (empty when it has no GT poses).
Trajectory GroundTruthTrajectory(const data::Sequence& seq, const std::vector<int64_t>& ids);

// Writes the estimate (TUM, camera -> world) and, if given, the ground truth.
void WriteTumTrajectory(const std::string& path, const Trajectory& t);

// The motion filter per tracked frame as CSV (frame_index, timestamp, motion_px, passed_filter, keyframe): the
// statistic SlamOptions::filter_thresh is compared with (empty for the first frame), whether the frame passed, and
// whether it is a keyframe at the end. For choosing a threshold: a network whose one-update flow stays below the
// threshold on moving frames keeps too few keyframes. Throws IoError when the file cannot be written.
void WriteMotionFilterCsv(const std::string& path, const slam::SlamResult& result);

}  // namespace eval
}  // namespace d3flow
