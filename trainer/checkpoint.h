// Training checkpoints: model, optimizer, step, sampler position, RNG state and run metadata in one LibTorch
// archive, written atomically (temp file in the same folder -> fsync -> rename -> fsync of the folder) so a
// crash or SIGKILL never leaves a partial checkpoint under the final name.
//
// Layout of <dir>/ckpt-<step, 9 digits>.pt (torch::serialize archive; docs/training.md):
//   model/...      the module's parameters and buffers (torch::nn::Module::save)
//   optimizer/...  Adam state (torch::optim::Optimizer::save)
//   meta_step, meta_samples_seen, meta_nonfinite_steps, meta_seed, meta_world_size, meta_total_steps  int64 [1]
//   meta_rng_cpu   the default CPU generator state (uint8)
#pragma once

#include <cstdint>
#include <string>

namespace torch {
namespace nn {
class Module;
}
namespace optim {
class Optimizer;
}
}  // namespace torch

namespace d3flow {
namespace train {

struct TrainState {
  int64_t step = 0;             // optimiser steps completed (the next step to run)
  int64_t samples_seen = 0;     // global sampler position: clips consumed by all ranks together
  int64_t nonfinite_steps = 0;  // steps skipped by the non-finite guard
  int64_t seed = 0;             // data / augmentation seed of the run
  int64_t world_size = 1;       // world size when saved (informational: resuming with another size is fine)
  int64_t total_steps = 0;      // the schedule's length
};

std::string CheckpointPath(const std::string& dir, int64_t step);

// Writes atomically; keeps the `keep` newest checkpoints of the folder (0 = keep all). IoError naming the file.
void SaveCheckpoint(const std::string& dir, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                    const TrainState& state, int keep = 3);

// The newest complete checkpoint of `dir` ("" when none). Temp files are ignored.
std::string LatestCheckpoint(const std::string& dir);

// Restores the model (and the optimizer, if given); returns the state. IoError naming the file when it cannot
// be read; InvalidArgument when the model's parameters do not match.
TrainState LoadCheckpoint(const std::string& path, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                          bool restore_rng = true);

// Finetuning start (`d3flow train --init`): sets the model's parameters and buffers from either a training
// checkpoint (LoadCheckpoint, no optimizer, no RNG) or a network checkpoint written by `d3flow export` (flat module
// paths plus "__d3flow_checkpoint_version", e.g. models/d3flow_h200_run16a.pt). Returns "training" or "network".
// IoError naming the file when it is neither; InvalidArgument naming the parameter that is missing or has another
// shape.
std::string InitModel(const std::string& path, torch::nn::Module& model);

}  // namespace train
}  // namespace d3flow
