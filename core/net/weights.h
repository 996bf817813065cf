// Checkpoints of D3FlowNet and initialisation from a DROID-SLAM state dict.
//
// Our checkpoint (SaveCheckpoint): a torch::serialize archive (TorchScript zip) holding every parameter and buffer
// under its module path ("fnet.conv1.weight", "update.dyn_flow.2.bias", ...) plus the int64 tensor
// "__d3flow_checkpoint_version" = [1] and "__d3flow_dynamic_branch" = [0 | 1] (0: SF-ablation weights; LoadCheckpoint
// sets the model's D3FlowNetOptions::dynamic_branch from it, absent = 1), and optionally the float64 tensor
// "__d3flow_filter_thresh" = [t]: the motion-filter threshold these weights are calibrated for (CheckpointMeta;
// `d3flow export --filter-thresh`; the SLAM runner uses it unless the user sets one), and likewise
// "__d3flow_keyframe_thresh" = [k] and "__d3flow_motion_damping" = [d] (the SLAM's keyframe-removal threshold and
// new-keyframe motion model calibrated with these weights, `d3flow export --keyframe-thresh / --motion-damping`;
// absent = the preset's / SlamOptions' defaults). Floating-point tensors are float32, or float16 with
// CheckpointMeta::fp16 (converted back to float32 on load). LoadCheckpoint is strict:
// every parameter present, shapes equal.
//
// DROID weights (LoadDroidStateDict): either a torch.save'd dict of tensors (droid.pth; torch.save's zip format,
// read with torch::pickle_load) or a torch::serialize archive of named tensors. Keys lose a leading "module."
// (DataParallel); update.weight.2.* and update.delta.2.* are cut to their first 2 output channels when the file
// has more (as DROID's demo does). Names absent from our model (e.g. DROID-only buffers) are reported, not fatal.
#pragma once

#include <string>
#include <vector>

#include "core/net/d3flow_net.h"

namespace d3flow {
namespace net {

// What a checkpoint says besides its tensors (the dynamic-branch flag is applied to the model directly).
struct CheckpointMeta {
  double filter_thresh = 0;  // motion-filter threshold calibrated for these weights; 0 = none recorded (DROID's)
  double keyframe_thresh = -1;  // SlamOptions::keyframe_thresh calibrated with them, >= 0; -1 = none recorded
  double motion_damping = -1;   // SlamOptions::motion_damping calibrated with them, [0, 1]; -1 = none recorded
  // Floating-point tensors stored as float16 (half the file; `d3flow export --fp16`). LoadCheckpoint converts them
  // to the model's float32 and reports here whether the file held any float16 tensor.
  bool fp16 = false;
};

// Throws d3flow::IoError when the file cannot be written, d3flow::InvalidArgument for a negative or non-finite
// meta.filter_thresh, or a keyframe_thresh / motion_damping that is neither -1 (none) nor valid (>= 0 / [0, 1]).
void SaveCheckpoint(D3FlowNet& model, const std::string& path, const CheckpointMeta& meta = {});
// Throws d3flow::IoError (unreadable / not a d3flow checkpoint / bad meta entry) or d3flow::InvalidArgument (missing
// parameter or shape mismatch, naming the parameter).
CheckpointMeta LoadCheckpoint(D3FlowNet& model, const std::string& path);

// A weighted mean of network checkpoints trained from one start ("model soup" / WiSE-FT: a continuation averaged
// with the weights it started from, or several continuations of one parent): every floating-point parameter and
// buffer of `model` becomes sum_i w_i * file_i / sum_i w_i (accumulated in float64), integer buffers come from the
// first file. Returns the first file's meta. Throws d3flow::InvalidArgument for no files, a size mismatch of
// `paths` and `weights`, a negative / non-finite weight or an all-zero sum, or files that disagree on the dynamic
// branch (SF-ablation weights do not mix with dual-flow ones; the message names the file), and whatever
// LoadCheckpoint throws for an unreadable file or a missing / misshapen parameter.
CheckpointMeta AverageCheckpoints(D3FlowNet& model, const std::vector<std::string>& paths,
                                  const std::vector<double>& weights);

struct DroidLoadReport {
  std::vector<std::string> loaded;      // our parameter names set from the file
  std::vector<std::string> unused;      // file entries with no counterpart in our model
  std::vector<std::string> not_in_file; // our parameters left at their initialisation (the D3Flow heads)
};
// Throws d3flow::IoError when unreadable, d3flow::InvalidArgument on a shape mismatch of a shared name.
DroidLoadReport LoadDroidStateDict(D3FlowNet& model, const std::string& path);

// Number of scalar parameters whose name starts with `prefix` ("" = all).
int64_t CountParameters(D3FlowNet& model, const std::string& prefix = "");

}  // namespace net
}  // namespace d3flow
