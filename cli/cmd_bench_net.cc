// `d3flow bench-net`: time and peak memory of D3FlowNet forward+backward on 6-frame clips and of one update
// iteration on a 12-frame, 48-edge graph (CUDA when available, else CPU).
// d3flow-cli-requires: d3flow_net
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <algorithm>
#include <fstream>
#include <functional>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "cli/commands.h"
#include "cli/slam_flags.h"
#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/net/d3flow_net.h"
#include "core/ops/amp.h"
#include "core/ops/corr_pyramid.h"
#include "core/ops/correlation.h"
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
  // --slam-pass HxW (issue 18): time the SLAM's inference pieces at that image size instead -- the update network's
  // per-edge pass (48 edges), the feature encoders (1 frame) and the correlation lookups, in every precision and
  // memory layout (fp32, autocast fp16 / bf16, fp16 / bf16 weights, channels-last).
  std::string slam_pass;
  int edges = 48;
  std::string alt_corr_kernel = "warp";  // ops::SetAltCorrLevelsKernel for the runs (--slam-pass times both as well)
  // cuDNN's autotuner (at::globalContext().setBenchmarkCuDNN) for the whole run: the warm-ups pay the tuning, the
  // timed runs show the steady state of fixed shapes (issue 18: what bucketed edge counts would buy the SLAM).
  std::string cudnn_benchmark = "off";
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


struct PassVariant {
  std::string name;
  at::ScalarType weights;   // the model copy's parameter dtype
  at::ScalarType autocast;  // Undefined: none
  bool channels_last;
};

// The SLAM's per-call inference pieces at one image size (see BenchNetArgs::slam_pass), median of `repeats` runs
// after 3 warm-ups each, with a device synchronisation around every timed run.
int RunSlamPass(const BenchNetArgs& a, const torch::Device& dev) {
  torch::NoGradGuard ng;
  int ht = 0, wd = 0;
  if (std::sscanf(a.slam_pass.c_str(), "%dx%d", &ht, &wd) != 2 || ht % 8 || wd % 8 || ht <= 0 || wd <= 0)
    throw InvalidArgument(OptionError("bench-net", "--slam-pass", a.slam_pass, "HxW, positive multiples of 8"));
  D3FLOW_CHECK_OPTION(a.edges >= 1, "bench-net", "--edges", std::to_string(a.edges));
  const int64_t h = ht / 8, w = wd / 8, e = a.edges;
  auto median_ms = [&](const std::function<void()>& fn) {
    for (int k = 0; k < 3; ++k) fn();
    Sync(dev);
    std::vector<double> t;
    for (int r = 0; r < a.repeats; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      fn();
      Sync(dev);
      t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    std::sort(t.begin(), t.end());
    return t[t.size() / 2];
  };
  std::printf("bench-net --slam-pass %dx%d on %s: 1/8 grid %lldx%lld, %lld edges, median of %d runs after 3 warm-ups;"
              " cudnn tf32 %s, matmul tf32 %s, cudnn benchmark %s, alt corr kernel %s\n",
              ht, wd, dev.str().c_str(), (long long)h, (long long)w, (long long)e, a.repeats,
              at::globalContext().allowTF32CuDNN() ? "on" : "off", at::globalContext().allowTF32CuBLAS() ? "on" : "off",
              at::globalContext().benchmarkCuDNN() ? "on" : "off", a.alt_corr_kernel.c_str());
  std::vector<PassVariant> variants{{"fp32", at::kFloat, at::ScalarType::Undefined, false},
                                    {"fp32 channels-last", at::kFloat, at::ScalarType::Undefined, true},
                                    {"autocast fp16", at::kFloat, at::kHalf, false},
                                    {"autocast bf16", at::kFloat, at::kBFloat16, false},
                                    {"fp16 weights", at::kHalf, at::ScalarType::Undefined, false},
                                    {"fp16 weights channels-last", at::kHalf, at::ScalarType::Undefined, true},
                                    {"bf16 weights channels-last", at::kBFloat16, at::ScalarType::Undefined, true}};
  auto o = torch::TensorOptions().device(dev);
  auto net32 = torch::randn({1, e, 128, h, w}, o).tanh();
  auto inp32 = torch::randn({1, e, 128, h, w}, o).relu();
  auto corr32 = torch::randn({1, e, 196, h, w}, o);
  auto motion32 = torch::randn({1, e, 4, h, w}, o);
  auto dyn32 = torch::randn({1, e, 4, h, w}, o);
  auto image = torch::rand({1, 1, 3, ht, wd}, o) * 255;
  std::printf("| variant | update pass ms (%lld edges) | encoders ms (1 frame) | max abs diff of delta vs fp32 |\n"
              "|---|---|---|---|\n", (long long)e);
  at::Tensor ref;
  for (const auto& v : variants) {
    if (!dev.is_cuda() && (v.weights == at::kHalf || v.autocast == at::kHalf)) continue;  // no CPU fp16 convs
    torch::manual_seed(7);
    net::D3FlowNet model{net::D3FlowNetOptions{}};
    model->to(dev, v.weights);
    model->eval();
    if (v.channels_last) net::ParametersToChannelsLast(*model);
    auto cast = [&](const at::Tensor& t) { return t.to(v.weights); };
    auto ni = cast(net32), ii = cast(inp32), ci = cast(corr32), mi = cast(motion32), di = cast(dyn32);
    auto update = model->update();
    net::UpdateOutput out;
    const double up_ms = median_ms([&] {
      ops::AutocastGuard ac(dev.type(), v.autocast);
      out = update->ForwardEdges(ni, ii, ci, mi, di);
    });
    const double enc_ms = median_ms([&] {
      ops::AutocastGuard ac(dev.type(), v.autocast);
      model->ExtractFeatures(cast(image));
    });
    auto delta = out.delta.to(at::kFloat);
    if (!ref.defined()) ref = delta;
    std::printf("| %s | %.3f | %.3f | %.3g |\n", v.name.c_str(), up_ms, enc_ms, (delta - ref).abs().max().item<double>());
    std::fflush(stdout);
  }
  // Correlation: the alt pyramid built from the frames' features and looked up for every edge (the SLAM's update
  // call now), against a stored volume pyramid looked up (the volume built once per edge when the edge is added).
  {
    const int64_t n = 12;
    auto fmaps = torch::randn({1, n, 128, h, w}, o);
    std::vector<int64_t> iv, jv;
    for (int64_t k = 0; k < e; ++k) iv.push_back(k % n), jv.push_back((k % n + 1 + k / n) % n);
    auto ti = torch::tensor(iv, torch::kLong).to(dev), tj = torch::tensor(jv, torch::kLong).to(dev);
    auto coords = (torch::rand({1, e, h, w, 2}, o) * torch::tensor({double(w), double(h)}, o));
    const double alt_ms = median_ms([&] { ops::AltCorrPyramid(fmaps, 4, 3).Lookup(coords, ti, tj); });
    const double alt_half_ms = dev.is_cuda() ? median_ms([&] { ops::AltCorrPyramid(fmaps, 4, 3, true).Lookup(coords, ti, tj); }) : 0.0;
    auto f1 = fmaps.index_select(1, ti), f2 = fmaps.index_select(1, tj);
    std::unique_ptr<ops::CorrPyramid> vol;
    const double build_ms = median_ms([&] { vol = std::make_unique<ops::CorrPyramid>(f1, f2, 4, 3); });
    const double look_ms = median_ms([&] { vol->Lookup(coords); });
    auto diff = (vol->Lookup(coords) - ops::AltCorrPyramid(fmaps, 4, 3).Lookup(coords, ti, tj)).abs().max().item<double>();
    std::printf("correlation, %lld edges: alt pyramid + lookup %.3f ms (half storage %.3f); volume pyramid build %.3f ms "
                "(all %lld edges), volume lookup %.3f ms; volume %.1f MB; max abs diff volume vs alt %.3g\n",
                (long long)e, alt_ms, alt_half_ms, build_ms, (long long)e, look_ms,
                double(e) * double(h * w) * double(h * w) * 4.0 * 4.0 / 3.0 / 1e6, diff);
    // The lookup alone (ops::AltCorrLevels, the pyramid built once) by each CUDA kernel (SetAltCorrLevelsKernel), on
    // the random coordinates above (incoherent: the tiled kernel mostly reads global memory) and on smooth ones (the
    // SLAM's case: a shifted grid with a slowly varying offset), float32 and float16 storage, with the largest
    // difference between the two kernels. The CPU has one kernel: the line is printed on CUDA only.
    if (dev.is_cuda()) {
      auto gy = torch::arange(h, o).view({1, 1, h, 1}).expand({1, e, h, w});
      auto gx = torch::arange(w, o).view({1, 1, 1, w}).expand({1, e, h, w});
      auto ph = torch::arange(e, o).view({1, e, 1, 1});
      auto smooth = torch::stack({gx + 2.5 * torch::sin(gy / 7 + ph) + 0.3 * ph - 1.0,
                                  gy + 1.5 * torch::cos(gx / 9 - ph) + 0.2 * ph - 0.5}, -1).contiguous();
      const std::string saved = ops::GetAltCorrLevelsKernel();
      for (bool half : {false, true}) {
        ops::AltCorrPyramid pyr(fmaps, 4, 3, half);
        for (int kind = 0; kind < 2; ++kind) {
          const at::Tensor& c = kind == 0 ? coords : smooth;
          double ms[2];
          at::Tensor res[2];
          const char* names[2] = {"warp", "tiled"};
          for (int k = 0; k < 2; ++k) {
            ops::SetAltCorrLevelsKernel(names[k]);
            ms[k] = median_ms([&] { pyr.Lookup(c, ti, tj); });
            res[k] = pyr.Lookup(c, ti, tj);
          }
          std::printf("correlation lookup only (alt_corr_levels, %lld edges, %s storage, %s coords): warp %.3f ms, "
                      "tiled %.3f ms (x%.2f); max abs diff tiled vs warp %.3g\n",
                      (long long)e, half ? "float16" : "float32", kind == 0 ? "random" : "smooth", ms[0], ms[1],
                      ms[1] > 0 ? ms[0] / ms[1] : 0.0, (res[1] - res[0]).abs().max().item<double>());
        }
      }
      ops::SetAltCorrLevelsKernel(saved);
    }
  }
  return 0;
}

int RunBenchNet(const BenchNetArgs& a) {
  D3FLOW_CHECK_OPTION(a.iters >= 1, "bench-net", "--iters", std::to_string(a.iters));
  D3FLOW_CHECK_OPTION(a.repeats >= 1, "bench-net", "--repeats", std::to_string(a.repeats));
  torch::Device dev = torch::kCPU;
  if (a.device == "cuda" || (a.device == "auto" && torch::cuda::is_available())) dev = torch::Device(torch::kCUDA, 0);
  else if (a.device != "cpu" && a.device != "auto")
    throw InvalidArgument(OptionError("bench-net", "--device", a.device, "one of auto, cpu, cuda"));
  ops::SetAltCorrLevelsKernel(a.alt_corr_kernel);  // CUDA only: the CPU lookup ignores it
  if (a.cudnn_benchmark == "on") {
    if (!dev.is_cuda())
      throw InvalidArgument(OptionError("bench-net", "--cudnn-benchmark", "on",
                                        "cuDNN's autotuner needs a CUDA device: use --device cuda"));
    at::globalContext().setBenchmarkCuDNN(true);
  }
  if (!a.slam_pass.empty()) return RunSlamPass(a, dev);
  net::D3FlowNetOptions opt;
  opt.alt_corr = a.alt;
  net::D3FlowNet model(opt);
  model->to(dev);
  std::printf("bench-net on %s (%s correlation, alt corr kernel %s), %d timed runs after 1 warm-up\n",
              dev.str().c_str(), a.alt ? "alt" : "volume", a.alt_corr_kernel.c_str(), a.repeats);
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
                sub->add_option("--slam-pass", a->slam_pass,
                                "HxW: time the SLAM's update pass, encoders and correlation lookups at that image size "
                                "in each precision / layout instead");
                sub->add_option("--edges", a->edges, "Edges of the --slam-pass update pass (48: the frontend's)");
                sub->add_flag("--alt", a->alt, "On-the-fly correlation instead of the stored volume");
                AddAltCorrKernelFlag(sub, &a->alt_corr_kernel);
                sub->add_option("--cudnn-benchmark", a->cudnn_benchmark,
                                "cuDNN's autotuner for every convolution of the run (on: the warm-ups tune each shape, "
                                "the timed runs show the fixed-shape steady state; CUDA only) or cuDNN's heuristic "
                                "(off)")
                    ->capture_default_str()
                    ->check(CLI::IsMember({"on", "off"}));
                sub->callback([fn, a] { *fn = [a] { return RunBenchNet(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
