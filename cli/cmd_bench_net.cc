// `d3flow bench-net`: time and peak memory of D3FlowNet forward+backward on 6-frame clips and of one update
// iteration on a 12-frame, 48-edge graph (CUDA when available, else CPU).
// d3flow-cli-requires: d3flow_net
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "cli/commands.h"
#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/net/d3flow_net.h"
#include "core/ops/device_memory.h"

namespace d3flow {
namespace cli {
namespace {

struct BenchNetArgs {
  std::string device = "auto";
  std::string sizes = "240x320,384x512";
  int iters = 8;     // update iterations in the training-style forward+backward
  int repeats = 3;   // timed runs after one warm-up
  bool alt = false;  // on-the-fly correlation
  std::string graph_size = "384x512";  // image size of the 12-frame, 48-edge update benchmark
};

// Peak memory since the last reset: CUDA allocator peak on GPU, process peak RSS (VmHWM) on CPU.
void ResetPeak(const torch::Device& dev) { ops::ResetPeakMemory(dev); }
double PeakMiB(const torch::Device& dev) { return ops::PeakMemoryMiB(dev); }
void Sync(const torch::Device& dev) {
  if (dev.is_cuda()) torch::cuda::synchronize();
}

struct Graph {
  torch::Tensor ii, jj;
};
// Edges (both directions) with 1 <= |i - j| <= max_dist, nearest first, at most max_edges.
Graph MakeGraph(int64_t n, int64_t max_dist, int64_t max_edges) {
  std::vector<int64_t> ii, jj;
  for (int64_t d = 1; d < n && static_cast<int64_t>(ii.size()) < max_edges; ++d) {
    if (d > max_dist) break;
    for (int64_t i = 0; i + d < n && static_cast<int64_t>(ii.size()) < max_edges; ++i) {
      ii.push_back(i), jj.push_back(i + d);
      if (static_cast<int64_t>(ii.size()) < max_edges) ii.push_back(i + d), jj.push_back(i);
    }
  }
  return {torch::tensor(ii, torch::kLong), torch::tensor(jj, torch::kLong)};
}

struct Inputs {
  torch::Tensor images, poses, disps, intrinsics;
};
Inputs MakeInputs(int64_t n, int64_t ht, int64_t wd, const torch::Device& dev) {
  auto o = torch::TensorOptions().device(dev);
  Inputs in;
  in.images = torch::rand({1, n, 3, ht, wd}, o) * 255;
  auto xi = torch::zeros({1, n, 6}, o);
  xi.select(2, 0).copy_(torch::arange(n, o) * 0.05);
  in.poses = geo::Exp(geo::Group::kSE3, xi);
  in.disps = torch::ones({1, n, ht / 8, wd / 8}, o);
  in.intrinsics = torch::tensor({wd / 8.0 * 0.9, wd / 8.0 * 0.9, wd / 16.0, ht / 16.0}, o).view({1, 1, 4}).repeat({1, n, 1});
  return in;
}

template <typename F>
std::pair<double, double> Time(const torch::Device& dev, int repeats, F fn) {
  fn();  // warm-up (allocator, cudnn autotune)
  Sync(dev);
  ResetPeak(dev);
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r) fn();
  Sync(dev);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / repeats;
  return {ms, PeakMiB(dev)};
}

int RunBenchNet(const BenchNetArgs& a) {
  D3FLOW_CHECK_OPTION(a.iters >= 1, "bench-net", "--iters", std::to_string(a.iters));
  D3FLOW_CHECK_OPTION(a.repeats >= 1, "bench-net", "--repeats", std::to_string(a.repeats));
  torch::Device dev = torch::kCPU;
  if (a.device == "cuda" || (a.device == "auto" && torch::cuda::is_available())) dev = torch::Device(torch::kCUDA, 0);
  else if (a.device != "cpu" && a.device != "auto")
    throw InvalidArgument(OptionError("bench-net", "--device", a.device, "one of auto, cpu, cuda"));
  net::D3FlowNetOptions opt;
  opt.alt_corr = a.alt;
  net::D3FlowNet model(opt);
  model->to(dev);
  std::printf("bench-net on %s (%s correlation), %d timed runs after 1 warm-up\n", dev.str().c_str(),
              a.alt ? "alt" : "volume", a.repeats);
  std::printf("peak memory: %s\n", dev.is_cuda() ? "CUDA allocator peak (allocated bytes)" : "process peak RSS (VmHWM)");
  std::stringstream ss(a.sizes);
  std::string item;
  while (std::getline(ss, item, ',')) {
    int ht = 0, wd = 0;
    if (std::sscanf(item.c_str(), "%dx%d", &ht, &wd) != 2 || ht % 8 || wd % 8 || ht <= 0 || wd <= 0)
      throw InvalidArgument(OptionError("bench-net", "--sizes", item, "HxW with H, W positive multiples of 8"));
    auto in = MakeInputs(6, ht, wd, dev);
    auto g = MakeGraph(6, 2, 1000);  // |i - j| <= 2 -> 18 edges (DROID's training graph core)
    auto r = Time(dev, a.repeats, [&] {
      auto outs = model->forward(in.images, in.poses, in.disps, in.intrinsics, g.ii, g.jj, a.iters);
      torch::Tensor loss = torch::zeros({}, in.disps.options());
      for (auto& o : outs) loss = loss + o.disps_up.mean() + o.optical_flow_up.abs().mean();
      loss.backward();
      model->zero_grad();
    });
    std::printf("  6 frames %dx%d, %lld edges, %d iterations, forward+backward: %9.1f ms, peak %8.1f MiB\n", ht, wd,
                (long long)g.ii.size(0), a.iters, r.first, r.second);
    std::fflush(stdout);
  }
  {
    torch::NoGradGuard ng;
    int ght = 0, gwd = 0;
    if (std::sscanf(a.graph_size.c_str(), "%dx%d", &ght, &gwd) != 2 || ght % 8 || gwd % 8 || ght <= 0 || gwd <= 0)
      throw InvalidArgument(OptionError("bench-net", "--graph-size", a.graph_size, "HxW, positive multiples of 8"));
    auto in = MakeInputs(12, ght, gwd, dev);
    auto g = MakeGraph(12, 3, 48);  // 42 edges with |i - j| <= 2, 6 with |i - j| = 3
    auto feats = model->ExtractFeatures(in.images);
    auto r = Time(dev, a.repeats, [&] { model->Update(feats, in.poses, in.disps, in.intrinsics, g.ii, g.jj, 1); });
    std::printf("  12 frames %dx%d, %lld edges, 1 update iteration (corr + GRU + 2 DBA steps, no grad): %9.1f ms, "
                "peak %8.1f MiB\n", ght, gwd, (long long)g.ii.size(0), r.first, r.second);
  }
  return 0;
}

Registrar reg{"bench-net", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<BenchNetArgs>();
                auto* sub = app.add_subcommand("bench-net", "Time D3FlowNet forward+backward and one update iteration");
                sub->add_option("--device", a->device, "auto | cpu | cuda");
                sub->add_option("--sizes", a->sizes, "Comma-separated HxW of the 6-frame clips");
                sub->add_option("--iters", a->iters, "Update iterations in forward+backward");
                sub->add_option("--repeats", a->repeats, "Timed runs (after one warm-up)");
                sub->add_option("--graph-size", a->graph_size, "HxW of the 12-frame, 48-edge update benchmark");
                sub->add_flag("--alt", a->alt, "On-the-fly correlation instead of the stored volume");
                sub->callback([fn, a] { *fn = [a] { return RunBenchNet(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
