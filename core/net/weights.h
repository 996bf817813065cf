// Checkpoints of D3FlowNet and initialisation from a DROID-SLAM state dict.
//
// Our checkpoint (SaveCheckpoint): a torch::serialize archive (TorchScript zip) holding every parameter and buffer
// under its module path ("fnet.conv1.weight", "update.dyn_flow.2.bias", ...) plus the int64 tensor
// "__d3flow_checkpoint_version" = [1] and "__d3flow_dynamic_branch" = [0 | 1] (0: SF-ablation weights; LoadCheckpoint
// sets the model's D3FlowNetOptions::dynamic_branch from it, absent = 1). LoadCheckpoint is strict: every parameter
// present, shapes equal.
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

// Throws d3flow::IoError when the file cannot be written.
void SaveCheckpoint(D3FlowNet& model, const std::string& path);
// Throws d3flow::IoError (unreadable / not a d3flow checkpoint) or d3flow::InvalidArgument (missing parameter or
// shape mismatch, naming the parameter).
void LoadCheckpoint(D3FlowNet& model, const std::string& path);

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
