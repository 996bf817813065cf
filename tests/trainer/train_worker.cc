// Test helper: one training process configured by key=value arguments, rank/world from the environment
// (torchrun's variables), so the distributed tests can spawn real ranks. Writes this rank's final parameters to
// <params>.rank<R> and exits 0, or prints the error and exits 1.
//   train_worker shard=S out=DIR steps=N [batch=B] [seed=S] [stop_after=N] [resume=auto] [params=FILE]
//                [loss_log=FILE] [timeout=SEC] [frames=F] [make_shard=1] [overlap=on|off] [amp=auto|bf16|off]
//                [model=tiny|d3flow] [iters=K] [bucket_mb=MB] [threads=T] [inject_nan=STEP]
#include <torch/torch.h>

#include <cstdio>
#include <map>
#include <string>

#include "tests/trainer/train_test_util.h"

int main(int argc, char** argv) {
  using namespace d3flow::train;
  std::map<std::string, std::string> kv;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    const size_t eq = a.find('=');
    if (eq == std::string::npos) {
      std::fprintf(stderr, "train_worker: bad argument '%s' (expected key=value)\n", a.c_str());
      return 2;
    }
    kv[a.substr(0, eq)] = a.substr(eq + 1);
  }
  auto get = [&](const std::string& k, const std::string& d) { return kv.count(k) ? kv[k] : d; };
  try {
    if (get("make_shard", "0") == "1") {
      testing::WriteSynthShard(get("shard", ""), {});
      return 0;
    }
    TrainOptions o = testing::FastOptions(get("shard", ""), get("out", ""));
    o.steps = std::stoll(get("steps", "6"));
    o.stop_after = std::stoll(get("stop_after", "0"));
    o.batch_size = std::stoi(get("batch", "1"));
    o.seed = std::stoull(get("seed", "0"));
    o.resume = get("resume", "");
    o.loss_log = get("loss_log", "");
    o.dist.timeout_s = std::stod(get("timeout", "30"));
    o.clip.frames = std::stoi(get("frames", "4"));
    o.checkpoint_every = std::stoll(get("checkpoint_every", "1000"));
    o.overlap_allreduce = get("overlap", "on") == "on";
    o.amp = get("amp", "auto");
    o.model.kind = get("model", "tiny");
    o.model.iters = std::stoll(get("iters", "1"));
    o.bucket_mb = std::stod(get("bucket_mb", "25"));
    o.threads = std::stoi(get("threads", "1"));
    o.inject_nan_at_step = std::stoll(get("inject_nan", "-1"));
    InstallStopSignalHandlers();
    TrainResult r = RunTraining(o);
    const std::string params = get("params", "");
    if (!params.empty()) torch::save(r.final_parameters, params + ".rank" + std::to_string(r.rank));
    std::printf("rank %d/%d: steps %lld..%lld, last loss %.9g%s\n", r.rank, r.world_size,
                static_cast<long long>(r.start_step), static_cast<long long>(r.end_step),
                r.losses.empty() ? 0.0 : r.losses.back(), r.stopped ? " (stopped)" : "");
    std::printf("rank %d timing: backward_s %.6f allreduce_s %.6f steps %lld\n", r.rank, r.backward_seconds,
                r.allreduce_seconds, static_cast<long long>(r.end_step - r.start_step));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "train_worker: error: %s\n", e.what());
    return 1;
  }
}
