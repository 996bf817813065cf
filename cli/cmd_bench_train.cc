// `d3flow bench-train`: training throughput -- clips/s, GPU memory and the share of time spent waiting for data --
// for one or more batch sizes, each a real `RunTraining` on the given shards (the production step: loader thread,
// forward, losses, backward, clip, Adam). Timings exclude the first --warmup steps (allocator and kernel warm-up).
// d3flow-cli-requires: d3flow_trainer
//
//   d3flow bench-train --shard a.h5 --shard b.h5 --device cuda --batch 1,4,8 --steps 25 --warmup 5
#include <CLI/CLI.hpp>

#include <unistd.h>

#include <cstdio>
#include <sstream>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "cli/train_flags.h"
#include "common/dir.h"
#include "common/error.h"
#include "trainer/trainer.h"

namespace d3flow {
namespace cli {
namespace {

struct BenchTrainOptions {
  train::TrainOptions t;
  std::vector<std::string> shards;
  std::string batches = "1";
  std::string crop = "224x160";
  std::string variant = "full";
  int steps = 25, warmup = 5;
  std::string scratch;
};

std::vector<int> ParseList(const std::string& s) {
  std::vector<int> v;
  std::stringstream ss(s);
  std::string x;
  while (std::getline(ss, x, ',')) {
    try {
      v.push_back(std::stoi(x));
    } catch (const std::exception&) {
      throw InvalidArgument("--batch '" + s + "': expected a comma-separated list of positive integers");
    }
    if (v.back() < 1) throw InvalidArgument("--batch '" + s + "': batch sizes must be >= 1");
  }
  if (v.empty()) throw InvalidArgument("--batch: empty list");
  return v;
}

int RunBenchTrain(BenchTrainOptions& c) {
  train::TrainOptions base = c.t;
  for (const auto& s : c.shards) base.shards.push_back(train::ShardSpec::Parse(s));
  base.loss_options.variant = losses::ParseVariant(c.variant);
  int w = 0, h = 0;
  ParseCrop("--crop", c.crop, &w, &h);
  base.clip.width = w, base.clip.height = h;
  if (c.steps <= c.warmup) throw InvalidArgument("--steps must exceed --warmup");
  const std::string scratch =
      c.scratch.empty() ? "/tmp/d3flow_bench_train_" + std::to_string(::getpid()) : c.scratch;
  std::printf("bench-train: %s, %dx%d, %d-frame clips, %d iterations, amp %s, %d steps (first %d not timed)\n",
              base.device.c_str(), w, h, base.clip.frames, static_cast<int>(base.model.iters), base.amp.c_str(), c.steps,
              c.warmup);
  std::printf("%6s %10s %10s %10s %12s %12s\n", "batch", "s/step", "clips/s", "data wait", "peak MiB", "loss");
  for (int b : ParseList(c.batches)) {
    train::TrainOptions o = base;
    o.batch_size = b;
    o.steps = c.steps;
    o.checkpoint_every = 1 << 30;
    o.progress = false;
    o.output_dir = scratch + "/b" + std::to_string(b);
    RemoveAll(o.output_dir);
    train::TrainResult r = train::RunTraining(o);
    double step = 0, wait = 0;
    int n = 0;
    for (size_t i = size_t(c.warmup); i < r.step_seconds.size(); ++i) {
      step += r.step_seconds[i];
      wait += r.wait_seconds[i];
      ++n;
    }
    if (r.rank == 0) {
      const double sps = n ? step / n : 0;
      std::printf("%6d %10.4f %10.2f %9.1f%% %12.1f %12.4f\n", b, sps, sps > 0 ? b / sps : 0,
                  step > 0 ? 100.0 * wait / step : 0, r.peak_gpu_memory_bytes / (1024.0 * 1024.0),
                  r.losses.empty() ? 0.0 : r.losses.back());
      std::fflush(stdout);
    }
    RemoveAll(o.output_dir);
  }
  RemoveAll(scratch);
  return 0;
}

Registrar reg{"bench-train", [](CLI::App& app, CommandFn* fn) {
  auto opts = std::make_shared<BenchTrainOptions>();
  train::TrainOptions& t = opts->t;
  CLI::App* cmd = app.add_subcommand("bench-train", "Training throughput: clips/s, GPU memory, data-wait share");
  cmd->add_option("--shard", opts->shards, "Shard path[:weight] (repeatable)")->required();
  cmd->add_option("--batch", opts->batches, "Batch sizes to measure, comma-separated (e.g. 1,4,8)");
  cmd->add_option("--steps", opts->steps, "Steps per batch size");
  cmd->add_option("--warmup", opts->warmup, "Untimed first steps");
  cmd->add_option("--crop", opts->crop, "Training crop WxH");
  cmd->add_option("--variant", opts->variant, "Loss ablation: sf | df | full");
  cmd->add_option("--iters", t.model.iters, "Update iterations per forward");
  cmd->add_option("--frames", t.clip.frames, "Frames per clip");
  cmd->add_option("--model", t.model.kind, "d3flow | tiny");
  cmd->add_option("--device", t.device, "auto | cpu | cuda");
  cmd->add_option("--amp", t.amp, "auto | bf16 | off")->check(CLI::IsMember({"auto", "bf16", "off"}));
  cmd->add_option("--prefetch", t.prefetch, "Batches loaded ahead");
  cmd->add_option("--threads", t.threads, "Torch intra-op threads (0 = default)");
  cmd->add_option("--scratch", opts->scratch, "Scratch folder for the runs' checkpoints (removed)");
  t.model.iters = 10;
  t.clip.frames = 6;
  cmd->callback([opts, fn] { *fn = [opts] { return RunBenchTrain(*opts); }; });
}};

}  // namespace
}  // namespace cli
}  // namespace d3flow
