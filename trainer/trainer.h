// The training controller: `d3flow train` (self-supervised D3FlowSLAM, or DROID's supervised baseline),
// data-parallel over torchrun-style ranks, with atomic checkpoints, resume, a non-finite guard, a progress
// line and Prometheus metrics. Options validated up front; Run() returns when done or stopped.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/losses/losses.h"
#include "core/losses/supervised.h"
#include "trainer/data.h"
#include "trainer/distributed.h"
#include "trainer/model.h"

namespace d3flow {
namespace train {

// What a step minimises, chosen once per run (not a string compared every step).
enum class Objective {
  kSelfSupervised,  // the paper's label-free objective (losses::SelfSupervisedLoss); reads no ground truth
  kSupervised,      // DROID's supervised losses (a baseline row): the loader reads gt/
};
// "self" | "supervised" (the --loss flag); InvalidArgument naming the flag otherwise.
Objective ParseObjective(const std::string& s);
const char* ObjectiveName(Objective o);

struct TrainOptions {
  std::vector<ShardSpec> shards;      // weighted mix (ShardSpec::Parse "path[:weight]")
  std::string output_dir;             // checkpoints (rank 0 writes); required
  std::string resume;                 // "" (fresh) | "auto" (newest in output_dir, fresh when none) | a file
  std::string init;                   // finetuning: model weights from this checkpoint (optimizer not restored)
  Objective objective = Objective::kSelfSupervised;
  losses::LossOptions loss_options;
  losses::SupervisedOptions supervised_options;
  ModelOptions model;
  ClipOptions clip;
  int64_t steps = 1000;               // schedule length (total optimiser steps), >= 1
  int64_t stop_after = 0;             // stop early after this step (0 = run to `steps`); for tests/preemption
  double max_seconds = 0;             // > 0: stop (checkpoint, like SIGTERM) once this much wall time has passed
                                      // since the first step began -- for fixed GPU budgets
  int batch_size = 1;                 // clips per rank per step, >= 1
  double lr = 2.5e-4;                 // OneCycle max lr (finetuning: 1e-4)
  double weight_decay = 1e-5;
  double pct_start = 0.01;            // OneCycle warm-up fraction, in (0, 1)
  std::string anneal = "linear";      // linear (DROID) | cos
  double clip_grad = 2.5;             // max global grad norm, > 0
  int64_t checkpoint_every = 1000;    // steps, >= 1
  int keep_checkpoints = 3;
  uint64_t seed = 0;                  // model init, sampler and augmentation
  int prefetch = 2;                   // batches loaded ahead by the loader thread, >= 1
  std::string device = "auto";        // auto | cpu | cuda
  DistributedOptions dist;
  double bucket_mb = 25;              // gradient all-reduce bucket size, > 0
  bool overlap_allreduce = true;      // all-reduce buckets from gradient hooks during backward (else after it);
                                      // bit-identical results either way (GradientSync)
  std::string amp = "auto";           // mixed precision of the forward: auto (= off; bf16 measured slower) | bf16 |
                                      // off. Losses and the DBA solve stay fp32; no gradient scaler (bf16)
  int metrics_port = -1;              // < 0: off; else serve /metrics on metrics_port + LOCAL_RANK (0 = any)
  std::string metrics_host = "0.0.0.0";
  bool progress = true;
  std::string loss_log;               // optional CSV written by rank 0: step,total,<terms>,lr,nonfinite
  int threads = 0;                    // torch intra-op threads (0 = LibTorch's default)
  bool skip_nonfinite = true;         // the guard; false = throw on a non-finite loss or gradient
  int64_t inject_nan_at_step = -1;    // testing hook: rank 0 multiplies the loss by NaN at this step
  void Validate() const;              // InvalidArgument naming the field and the violated constraint
};

struct TrainResult {
  int64_t start_step = 0, end_step = 0;   // steps [start, end) ran in this call
  int64_t nonfinite_steps = 0;            // total (checkpointed runs included)
  int64_t samples_seen = 0;
  std::vector<double> losses;             // rank-averaged total loss per step run
  bool stopped = false;                   // by SIGTERM / the stop flag (a checkpoint was written)
  std::string last_checkpoint;
  int world_size = 1, rank = 0;
  std::vector<at::Tensor> final_parameters;  // this rank's parameters at the end (CPU copies, module order)
  std::string backend = "local";          // distributed backend: local | gloo | nccl
  std::string amp = "off";                // resolved: bf16 | off
  double backward_seconds = 0;            // this call's total time in backward() (overlap: hooks included)
  double allreduce_seconds = 0;           // this call's total time blocked on gradient + control collectives
                                          // after backward (overlap: only what backward did not hide)
  double peak_gpu_memory_bytes = 0;       // CUDA caching allocator's peak allocated bytes (0 on CPU)
  std::vector<double> step_seconds;       // wall time of each step run (data wait included)
  std::vector<double> wait_seconds;       // of which waiting for the loader thread
};

// OneCycle learning rate (PyTorch's OneCycleLR, cycle_momentum off): from max_lr/25 up to max_lr over
// pct_start * total steps, then down to max_lr/25/1e4, linearly (DROID) or by cosine.
double OneCycleLr(int64_t step, int64_t total, double max_lr, double pct_start, bool cosine);

// Sets the process-wide stop flag on SIGTERM / SIGINT (checked between steps: checkpoint, then exit) and ignores
// SIGPIPE (a dead peer then fails the collective instead of killing the rank).
void InstallStopSignalHandlers();
std::atomic<bool>& StopFlag();

// The training controller: setup in the constructor (device and ranks, metrics, model and optimiser with
// resume / init and the broadcast, the loader), then Step() / Checkpoint() until Done(), or Run() for the whole
// schedule with checkpoints every checkpoint_every steps, on a stop request and at the end.
class Trainer {
 public:
  Trainer(const TrainOptions& options, Distributed* dist = nullptr);  // throws like RunTraining
  ~Trainer();
  Trainer(const Trainer&) = delete;
  Trainer& operator=(const Trainer&) = delete;
  bool Done() const;     // the schedule (or stop_after) is complete
  int64_t step() const;  // the next step to run
  bool Step();           // one optimiser step; true when any rank asked to stop (SIGTERM, max_seconds)
  void Checkpoint();     // rank 0 writes the checkpoint of the current step
  TrainResult Run();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Runs training (Trainer(options, dist).Run()). `dist` may be null: it is then created from the environment (torchrun variables).
// Throws InvalidArgument / IoError for bad options or data, std::runtime_error when a collective fails (a
// rank died or timed out: the message names the step and the rank).
TrainResult RunTraining(const TrainOptions& options, Distributed* dist = nullptr);

}  // namespace train
}  // namespace d3flow
