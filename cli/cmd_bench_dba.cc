// `d3flow bench-dba`: ms per no-grad DBA step of the eager FastStep (the default planned step, core/ba/dba.cc)
// against the fused step (ba::Options::fused_step, core/ba/fused_step.h) on frontend-like random but well-posed
// problems (a band graph over the window, nearest frames first: 12 frames, 48 / 60 edges, P = frames - fixed free
// poses), at the 1/8-resolution map sizes of 240x320 (30x40) and 240x808 (30x101). On CUDA: CUDA events on the
// current stream, plus the fused step's kernels one by one (assembly / depth / Schur / solve / disp / retract,
// ba::SetFusedKernelTimer: events around every launch, one synchronisation per step) and the fused step with the
// solve's matrix forced into global memory (ba::SetFusedSolveMemory). On CPU: a host clock. Prints a markdown table
// and the max abs difference of the fused result against FastStep after one step.
// d3flow-cli-requires: d3flow_ba
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "cli/commands.h"
#include "common/error.h"
#include "core/ba/dba.h"
#include "core/ba/fused_step.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace cli {
namespace {

struct BenchDbaArgs {
  std::string device = "auto";
  std::string dtype = "float32";
  std::string sizes = "30x40,30x101";  // map sizes (1/8 resolution)
  std::string edges = "48,60";
  int frames = 12;
  int fixed = 2;  // fixed poses (ba::Options::fixedp): P = frames - fixed
  int batch = 1;
  int repeats = 50;
  int warmup = 3;
};

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) out.push_back(item);
  }
  return out;
}

struct Problem {
  torch::Tensor target, weight, eta, poses, disps, intrinsics, ii, jj;
};

// Both directions of 1 <= |i - j| <= radius, nearest first, the first `edges` of them (radius: the smallest that
// gives that many); poses moving along x with a small random perturbation, disparities in [0.4, 1], targets = the
// true reprojection + noise, weights in [0, 1], eta = 1e-3: positive definite, as the frontend's systems.
Problem MakeProblem(int64_t b, int64_t n, int64_t edges, int64_t h, int64_t w, const torch::Device& dev,
                    torch::Dtype dtype, uint64_t seed) {
  torch::manual_seed(seed);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  std::vector<int64_t> ii, jj;
  for (int64_t d = 1; d < n && static_cast<int64_t>(ii.size()) < edges; ++d)
    for (int64_t i = 0; i + d < n; ++i)
      for (int s = 0; s < 2; ++s)
        if (static_cast<int64_t>(ii.size()) < edges) ii.push_back(s ? i + d : i), jj.push_back(s ? i : i + d);
  Problem p;
  auto xi = 0.02 * torch::randn({b, n, 6}, f64);
  xi.select(2, 0) += 0.05 * torch::arange(n, f64);
  p.poses = geo::Exp(geo::Group::kSE3, xi);
  p.disps = 0.4 + 0.6 * torch::rand({b, n, h, w}, f64);
  p.intrinsics = torch::tensor({w * 0.9, w * 0.9, w / 2.0, h / 2.0}, f64).view({1, 1, 4}).repeat({b, n, 1});
  p.ii = torch::tensor(ii, torch::kLong);
  p.jj = torch::tensor(jj, torch::kLong);
  auto coords = geo::ProjectiveTransform(p.poses, p.disps, p.intrinsics, p.ii, p.jj).coords;
  p.target = coords + 0.3 * torch::randn(coords.sizes(), f64);
  p.weight = torch::rand(coords.sizes(), f64);
  p.eta = torch::full({b, n, h, w}, 1e-3, f64);
  auto c = [&](const torch::Tensor& t) { return t.to(dev, dtype); };
  p.target = c(p.target), p.weight = c(p.weight), p.eta = c(p.eta), p.poses = c(p.poses), p.disps = c(p.disps);
  p.intrinsics = c(p.intrinsics), p.ii = p.ii.to(dev), p.jj = p.jj.to(dev);
  return p;
}

// Mean ms per call: CUDA events on CUDA, a host clock on CPU; after `warmup` untimed calls.
template <typename F>
double TimeMs(const torch::Device& dev, int warmup, int repeats, F fn) {
  for (int r = 0; r < warmup; ++r) fn();
  if (dev.is_cuda()) {
    torch::cuda::synchronize();
    return ba::CudaEventTimeMs(fn, repeats, dev.index());
  }
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r) fn();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / repeats;
}

double MaxAbs(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

int RunBenchDba(const BenchDbaArgs& a) {
  D3FLOW_CHECK_OPTION(a.repeats >= 1, "bench-dba", "--repeats", std::to_string(a.repeats));
  D3FLOW_CHECK_OPTION(a.warmup >= 0, "bench-dba", "--warmup", std::to_string(a.warmup));
  D3FLOW_CHECK_OPTION(a.frames >= 2, "bench-dba", "--frames", std::to_string(a.frames));
  D3FLOW_CHECK_OPTION(a.fixed >= 0 && a.fixed < a.frames, "bench-dba", "--fixed", std::to_string(a.fixed));
  D3FLOW_CHECK_OPTION(a.batch >= 1, "bench-dba", "--batch", std::to_string(a.batch));
  torch::Device dev = torch::kCPU;
  if (a.device == "cuda" || (a.device == "auto" && torch::cuda::is_available())) dev = torch::Device(torch::kCUDA, 0);
  else if (a.device != "cpu" && a.device != "auto")
    throw InvalidArgument(OptionError("bench-dba", "--device", a.device, "one of auto, cpu, cuda"));
  torch::Dtype dtype = torch::kFloat32;
  if (a.dtype == "float64") dtype = torch::kFloat64;
  else if (a.dtype != "float32")
    throw InvalidArgument(OptionError("bench-dba", "--dtype", a.dtype, "float32 or float64"));
  std::vector<std::pair<int, int>> sizes;
  for (const auto& s : Split(a.sizes)) {
    int h = 0, w = 0;
    char extra = 0;
    if (std::sscanf(s.c_str(), "%dx%d%c", &h, &w, &extra) != 2 || h <= 0 || w <= 0)
      throw InvalidArgument(OptionError("bench-dba", "--sizes", a.sizes, "comma-separated HxW of the 1/8-resolution maps"));
    sizes.emplace_back(h, w);
  }
  std::vector<int64_t> edges;
  const int64_t max_edges = int64_t(a.frames) * (a.frames - 1);
  for (const auto& s : Split(a.edges)) {
    char* end = nullptr;
    const long v = std::strtol(s.c_str(), &end, 10);
    if (end == s.c_str() || *end != 0 || v < 1 || v > max_edges)
      throw InvalidArgument(OptionError("bench-dba", "--edges", a.edges,
                                        "comma-separated edge counts, 1.." + std::to_string(max_edges)));
    edges.push_back(v);
  }
  if (sizes.empty()) throw InvalidArgument(OptionError("bench-dba", "--sizes", a.sizes, "at least one HxW"));
  if (edges.empty()) throw InvalidArgument(OptionError("bench-dba", "--edges", a.edges, "at least one count"));
  const bool kernels = dev.is_cuda() && ba::HaveFusedStepKernel();
  if (dev.is_cuda() && !kernels)
    std::printf("note: this build has no fused CUDA kernels: the fused column falls back to FastStep\n");
  const int64_t P = a.frames - a.fixed;
  std::printf("bench-dba on %s, %s, %d frames, %d fixed (P = %lld free poses%s), batch %d, %d timed steps after %d "
              "warm-up, %s\n\n",
              dev.str().c_str(), a.dtype.c_str(), a.frames, a.fixed, static_cast<long long>(P),
              P > ba::kFusedMaxFreePoses ? ": beyond kFusedMaxFreePoses, the fused flag is ignored" : "", a.batch,
              a.repeats, a.warmup, dev.is_cuda() ? "CUDA events" : "host clock");
  std::printf("ms per step; the fused kernels (CUDA only) timed separately with events around every launch\n\n");
  std::printf("| maps | hw | edges | P | FastStep | fused | speed-up | fused, global-memory solve | assembly | depth | "
              "schur | solve | disp | retract | solve matrix | max abs d poses | max abs d disps |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  std::fflush(stdout);
  uint64_t seed = 1;
  for (const auto& hw : sizes) {
    for (int64_t e : edges) {
      const Problem p = MakeProblem(a.batch, a.frames, e, hw.first, hw.second, dev, dtype, seed++);
      torch::NoGradGuard ng;
      ba::Options eager, fused;
      eager.fixedp = fused.fixedp = a.fixed;
      fused.fused_step = true;
      const ba::StepPlan plan = ba::MakeStepPlan(p.ii, p.jj, a.frames, a.fixed, dev);
      auto step = [&](const ba::Options& o) {
        return ba::DenseBAStep(plan, p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, o);
      };
      const auto ref = step(eager);
      const auto got = step(fused);
      const double dp = MaxAbs(ref.first, got.first), dd = MaxAbs(ref.second, got.second);
      const double t_eager = TimeMs(dev, a.warmup, a.repeats, [&] { step(eager); });
      const double t_fused = TimeMs(dev, a.warmup, a.repeats, [&] { step(fused); });
      char global[32] = "n/a", k[6][32], mem[32] = "n/a";
      for (auto& s : k) std::snprintf(s, sizeof(s), "n/a");
      if (kernels) {
        ba::SetFusedSolveMemory(ba::FusedSolveMemory::kGlobal);
        const double t_global = TimeMs(dev, a.warmup, a.repeats, [&] { step(fused); });
        ba::SetFusedSolveMemory(ba::FusedSolveMemory::kAuto);
        std::snprintf(global, sizeof(global), "%.3f", t_global);
        ba::FusedKernelTimes times;
        ba::SetFusedKernelTimer(&times);
        for (int r = 0; r < a.repeats; ++r) step(fused);
        ba::SetFusedKernelTimer(nullptr);
        const double n = std::max<int64_t>(times.steps, 1);
        const double v[6] = {times.assembly, times.depth, times.schur, times.solve, times.disp, times.retract};
        for (int i = 0; i < 6; ++i) std::snprintf(k[i], sizeof(k[i]), "%.3f", v[i] / n);
        std::snprintf(mem, sizeof(mem), "%s", times.solve_shared ? "shared" : "global");
      }
      std::printf("| %dx%d | %d | %lld | %lld | %.3f | %.3f | %.2fx | %s | %s | %s | %s | %s | %s | %s | %s | %.3g | %.3g |\n",
                  hw.first, hw.second, hw.first * hw.second, static_cast<long long>(e), static_cast<long long>(P),
                  t_eager, t_fused, t_eager / t_fused, global, k[0], k[1], k[2], k[3], k[4], k[5], mem, dp, dd);
      std::fflush(stdout);
    }
  }
  return 0;
}

Registrar reg{"bench-dba", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<BenchDbaArgs>();
                auto* sub = app.add_subcommand(
                    "bench-dba", "Time one no-grad DBA step: eager FastStep vs the fused step (and its kernels)");
                sub->add_option("--device", a->device, "auto | cpu | cuda");
                sub->add_option("--dtype", a->dtype, "float32 | float64");
                sub->add_option("--sizes", a->sizes, "Comma-separated HxW of the 1/8-resolution maps");
                sub->add_option("--edges", a->edges, "Comma-separated edge counts (nearest frames first)");
                sub->add_option("--frames", a->frames, "Frames in the window");
                sub->add_option("--fixed", a->fixed, "Fixed poses (P = frames - fixed free poses)");
                sub->add_option("--batch", a->batch, "Batch size");
                sub->add_option("--repeats", a->repeats, "Timed steps");
                sub->add_option("--warmup", a->warmup, "Untimed steps before each timing");
                sub->callback([fn, a] { *fn = [a] { return RunBenchDba(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
