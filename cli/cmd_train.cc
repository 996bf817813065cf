// `d3flow train`: self-supervised training of D3FlowNet on HDF5 shards, data-parallel under torchrun/Slurm.
// d3flow-cli-requires: d3flow_trainer
//
//   d3flow train --shard a.h5:2 --shard b.h5 --output runs/x [--resume auto] [--steps 300000] ...
//   torchrun --no-python --nproc-per-node 4 d3flow train ...          (rank/world from torchrun's environment)
//   finetuning on unlabeled sequences: d3flow train --init runs/x/ckpt-000300000.pt --lr 1e-4 --shard new.h5 ...
//   mixed precision: --amp auto|bf16|off; all-reduce overlapped with backward: --overlap-allreduce on|off
#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "cli/train_flags.h"
#include "common/error.h"
#include "trainer/trainer.h"

namespace d3flow {
namespace cli {
namespace {

struct TrainCommandOptions {
  train::TrainOptions t;
  std::vector<std::string> shards;
  std::string variant = "full";
  std::string crop;  // WxH
  std::vector<double> scale_range;  // LO HI
  std::string overlap = "on";
  std::string init_translation = "flow";
  std::string loss = "self";
};

int RunTrain(TrainCommandOptions& c) {
  train::TrainOptions& t = c.t;
  for (const auto& s : c.shards) t.shards.push_back(train::ShardSpec::Parse(s));
  t.objective = train::ParseObjective(c.loss);
  t.loss_options.variant = losses::ParseVariant(c.variant);
  t.clip.init_translation = ParseInitTranslation(c.init_translation);
  t.overlap_allreduce = c.overlap == "on";
  if (!c.crop.empty()) ParseCrop("--crop", c.crop, &t.clip.width, &t.clip.height);
  if (!c.scale_range.empty()) {
    t.clip.augment.min_scale = c.scale_range[0];
    t.clip.augment.max_scale = c.scale_range[1];
  }
  train::InstallStopSignalHandlers();
  train::TrainResult r = train::RunTraining(t);
  if (r.rank == 0) {
    std::printf("trained steps %lld..%lld on %d rank(s); samples %lld; non-finite steps skipped %lld%s\n",
                static_cast<long long>(r.start_step), static_cast<long long>(r.end_step), r.world_size,
                static_cast<long long>(r.samples_seen), static_cast<long long>(r.nonfinite_steps),
                r.stopped ? " (stopped by signal)" : "");
    if (!r.losses.empty()) {
      std::printf("loss first %.6f last %.6f\n", r.losses.front(), r.losses.back());
    }
    if (!r.last_checkpoint.empty()) std::printf("checkpoint %s\n", r.last_checkpoint.c_str());
    std::printf("backend %s, amp %s; backward %.3f s, all-reduce wait %.3f s in total; peak GPU memory %.1f MiB\n",
                r.backend.c_str(), r.amp.c_str(), r.backward_seconds, r.allreduce_seconds,
                r.peak_gpu_memory_bytes / (1024.0 * 1024.0));
  }
  return 0;
}

Registrar reg{"train", [](CLI::App& app, CommandFn* fn) {
  auto opts = std::make_shared<TrainCommandOptions>();
  train::TrainOptions& t = opts->t;
  CLI::App* cmd = app.add_subcommand("train", "Train D3FlowNet self-supervised on HDF5 shards (torchrun-aware)");
  cmd->add_option("--shard", opts->shards, "Shard path[:weight] (repeatable; weights mix shards)")->required();
  cmd->add_option("--output", t.output_dir, "Checkpoint folder")->required();
  cmd->add_option("--resume", t.resume, "auto (newest checkpoint in --output, if any) or a checkpoint file");
  cmd->add_option("--init", t.init, "Initialise the model from a checkpoint (finetuning; fresh optimizer)");
  cmd->add_option("--loss", opts->loss, "self (paper) | supervised (DROID baseline, reads gt/)")
      ->check(CLI::IsMember({"self", "supervised"}));
  cmd->add_option("--variant", opts->variant, "Loss ablation: sf | df | full");
  cmd->add_option("--model", t.model.kind, "d3flow | tiny (a small stand-in for tests)");
  cmd->add_option("--iters", t.model.iters, "Update iterations per forward");
  cmd->add_option("--frames", t.clip.frames, "Frames per clip");
  cmd->add_option("--crop", opts->crop, "Training crop WxH (multiples of 8; default: shard size)");
  cmd->add_flag("!--no-augment", t.clip.augment.enabled, "Disable augmentation (colour jitter, grey, scale+crop)");
  cmd->add_option("--scale-range", opts->scale_range,
                  "Augmentation: the clip is resized by s in [LO, HI] before the crop (default 1 1.25; LO < 1 also "
                  "shows the network smaller pixel scales, e.g. the SLAM's resized frames; the crop size is kept)")
      ->expected(2);
  cmd->add_option("--steps", t.steps, "Total optimiser steps (OneCycle length)");
  cmd->add_option("--stop-after", t.stop_after, "Stop after this step (0: run to --steps)");
  cmd->add_option("--max-seconds", t.max_seconds,
                  "Stop and checkpoint once this much wall time has passed (0: no limit; for fixed GPU budgets)");
  cmd->add_option("--batch", t.batch_size, "Clips per rank per step");
  cmd->add_option("--lr", t.lr, "Max learning rate (OneCycle; finetuning 1e-4)");
  cmd->add_option("--weight-decay", t.weight_decay, "Adam weight decay");
  cmd->add_option("--clip-grad", t.clip_grad, "Gradient norm clip");
  cmd->add_option("--pct-start", t.pct_start, "OneCycle warm-up fraction");
  cmd->add_option("--checkpoint-every", t.checkpoint_every, "Checkpoint period in steps");
  AddObjectiveFlags(cmd, &t.loss_options, &t.model, &opts->init_translation);
  cmd->add_option("--seed", t.seed, "Seed of model init, sampler and augmentation");
  cmd->add_option("--prefetch", t.prefetch, "Batches loaded ahead");
  cmd->add_option("--device", t.device, "auto | cpu | cuda");
  cmd->add_option("--threads", t.threads, "Torch intra-op threads (0 = default)");
  cmd->add_option("--dist-timeout", t.dist.timeout_s, "Store / collective timeout in seconds");
  cmd->add_option("--backend", t.dist.backend, "auto | gloo | nccl");
  cmd->add_option("--bucket-mb", t.bucket_mb, "Gradient all-reduce bucket size in MB");
  cmd->add_option("--overlap-allreduce", opts->overlap, "on: all-reduce gradient buckets during backward | off")
      ->check(CLI::IsMember({"on", "off"}));
  cmd->add_option("--amp", t.amp, "Mixed precision: auto (= off: bf16 measured 10 % slower on an H200, 16 % less memory) | bf16 | off")
      ->check(CLI::IsMember({"auto", "bf16", "off"}));
  cmd->add_option("--metrics-port", t.metrics_port, "Serve /metrics on this port + LOCAL_RANK (-1 off, 0 any)");
  cmd->add_option("--metrics-host", t.metrics_host, "Metrics bind address");
  cmd->add_option("--loss-log", t.loss_log, "CSV of per-step losses (rank 0)");
  cmd->add_option("--inject-nan-at", t.inject_nan_at_step, "Testing: rank 0's loss becomes NaN at this step");
  cmd->add_flag("!--no-progress", t.progress, "No progress line");
  cmd->callback([opts, fn] { *fn = [opts] { return RunTrain(*opts); }; });
}};

}  // namespace
}  // namespace cli
}  // namespace d3flow
