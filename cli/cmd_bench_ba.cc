// `d3flow bench-ba`: ms per DBA step and peak memory of the dense-E reference, the sparse per-edge Schur solve
// with ATen assembly, and the sparse solve with the CUDA assembly kernel, on a frontend-sized graph (12 frames,
// 48 edges) and a backend-sized one (64 frames, ~600 edges) at 30x40 (= 240x320 / 8).
// d3flow-cli-requires: d3flow_ba
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <torch/torch.h>

#include "cli/commands.h"
#include "common/error.h"
#include "core/ops/device_memory.h"
#include "core/ba/ba_assembly.h"
#include "core/ba/dba.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"

namespace d3flow {
namespace cli {
namespace {

struct BenchBaArgs {
  std::string device = "auto";
  std::string dtype = "float32";
  std::string size = "30x40";  // map size (1/8 resolution)
  int repeats = 5;
  bool grad = false;        // also time forward+backward (training) for the differentiable backends
  bool skip_dense = false;  // skip the dense-E reference (slow on the backend graph on CPU)
};

// Peak memory since ResetPeak: CUDA allocator peak (allocated bytes) on GPU, process peak RSS on CPU (VmHWM,
// reset through /proc/self/clear_refs, so it includes everything resident, not only this step).
void ResetPeak(const torch::Device& dev) { ops::ResetPeakMemory(dev); }
double PeakMiB(const torch::Device& dev) { return ops::PeakMemoryMiB(dev); }
double AllocatedMiB(const torch::Device& dev) { return dev.is_cuda() ? ops::CurrentMemoryBytes(dev) / 1048576.0 : 0.0; }
void Sync(const torch::Device& dev) {
  if (dev.is_cuda()) torch::cuda::synchronize();
}

struct Problem {
  torch::Tensor target, weight, eta, poses, disps, intrinsics, ii, jj;
  int64_t n = 0;
};

// Both directions of 1 <= |i - j| <= radius, nearest first, at most max_edges.
Problem MakeProblem(int64_t n, int64_t radius, int64_t max_edges, int64_t h, int64_t w, const torch::Device& dev,
                    torch::Dtype dtype) {
  torch::manual_seed(0);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  std::vector<int64_t> ii, jj;
  for (int64_t d = 1; d <= radius && d < n; ++d)
    for (int64_t i = 0; i + d < n; ++i)
      for (int s = 0; s < 2; ++s)
        if (static_cast<int64_t>(ii.size()) < max_edges) ii.push_back(s ? i + d : i), jj.push_back(s ? i : i + d);
  Problem p;
  p.n = n;
  auto xi = 0.02 * torch::randn({1, n, 6}, f64);
  xi.select(2, 0) += 0.05 * torch::arange(n, f64);
  p.poses = geo::Exp(geo::Group::kSE3, xi);
  p.disps = 0.4 + 0.6 * torch::rand({1, n, h, w}, f64);
  p.intrinsics = torch::tensor({w * 0.9, w * 0.9, w / 2.0, h / 2.0}, f64).view({1, 1, 4}).repeat({1, n, 1});
  p.ii = torch::tensor(ii, torch::kLong);
  p.jj = torch::tensor(jj, torch::kLong);
  auto coords = geo::ProjectiveTransform(p.poses, p.disps, p.intrinsics, p.ii, p.jj).coords;
  p.target = coords + 0.3 * torch::randn(coords.sizes(), f64);
  p.weight = torch::rand(coords.sizes(), f64);
  p.eta = torch::full({1, n, h, w}, 1e-3, f64);
  auto c = [&](const torch::Tensor& t) { return t.to(dev, dtype); };
  p.target = c(p.target), p.weight = c(p.weight), p.eta = c(p.eta), p.poses = c(p.poses), p.disps = c(p.disps);
  p.intrinsics = c(p.intrinsics), p.ii = p.ii.to(dev), p.jj = p.jj.to(dev);
  return p;
}

template <typename F>
std::pair<double, double> Time(const torch::Device& dev, int repeats, F fn) {
  fn();  // warm-up
  Sync(dev);
  ResetPeak(dev);
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r) fn();
  Sync(dev);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / repeats;
  return {ms, PeakMiB(dev)};
}

const char* Name(ba::Backend b) {
  switch (b) {
    case ba::Backend::kDenseReference: return "dense-E reference";
    case ba::Backend::kSparseATen: return "sparse, ATen assembly";
    case ba::Backend::kSparseKernel: return "sparse, CUDA kernel";
    default: return "auto";
  }
}

int RunBenchBa(const BenchBaArgs& a) {
  D3FLOW_CHECK_OPTION(a.repeats >= 1, "bench-ba", "--repeats", std::to_string(a.repeats));
  torch::Device dev = torch::kCPU;
  if (a.device == "cuda" || (a.device == "auto" && torch::cuda::is_available())) dev = torch::Device(torch::kCUDA, 0);
  else if (a.device != "cpu" && a.device != "auto")
    throw InvalidArgument(OptionError("bench-ba", "--device", a.device, "one of auto, cpu, cuda"));
  torch::Dtype dtype = torch::kFloat32;
  if (a.dtype == "float64") dtype = torch::kFloat64;
  else if (a.dtype != "float32")
    throw InvalidArgument(OptionError("bench-ba", "--dtype", a.dtype, "float32 or float64"));
  int h = 0, w = 0;
  if (std::sscanf(a.size.c_str(), "%dx%d", &h, &w) != 2 || h <= 0 || w <= 0)
    throw InvalidArgument(OptionError("bench-ba", "--size", a.size, "HxW of the 1/8-resolution maps, positive"));
  std::printf("bench-ba on %s, %s, maps %dx%d, %d timed steps after 1 warm-up (CUDA kernel in this build: %s)\n",
              dev.str().c_str(), a.dtype.c_str(), h, w, a.repeats, ba::HaveAssemblyKernel() ? "yes" : "no");
  std::printf("peak memory: %s\n", dev.is_cuda() ? "CUDA allocator peak of allocated bytes during the steps, "
                                                   "inputs included"
                                                 : "process peak RSS (VmHWM) during the steps");
  struct Graph {
    const char* name;
    int64_t n, radius, max_edges;
  };
  const Graph graphs[] = {{"frontend", 12, 3, 48}, {"backend", 64, 5, 600}};
  for (const auto& g : graphs) {
    auto p = MakeProblem(g.n, g.radius, g.max_edges, h, w, dev, dtype);
    ba::Options opts;
    opts.fixedp = 1;
    const int64_t e = p.ii.size(0), m = std::get<0>(at::_unique2(p.ii)).size(0);
    const double dense_mib = 6.0 * (g.n - 1) * m * h * w * torch::elementSize(dtype) / 1048576.0;
    std::printf("%s graph: %lld frames, %lld edges, %lld source frames (the dense E is %.1f MiB)", g.name,
                (long long)g.n, (long long)e, (long long)m, dense_mib);
    if (dev.is_cuda()) std::printf(", inputs %.1f MiB allocated", AllocatedMiB(dev));
    std::printf("\n");
    std::fflush(stdout);
    std::vector<ba::Backend> backends;
    if (!a.skip_dense) backends.push_back(ba::Backend::kDenseReference);
    backends.push_back(ba::Backend::kSparseATen);
    if (dev.is_cuda() && ba::HaveAssemblyKernel()) backends.push_back(ba::Backend::kSparseKernel);
    for (auto backend : backends) {
      torch::NoGradGuard ng;
      auto r = Time(dev, a.repeats, [&] {
        ba::DenseBAStep(p.target, p.weight, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts, backend);
      });
      std::printf("  %-24s DBA step (no grad): %9.2f ms, peak %8.1f MiB\n", Name(backend), r.first, r.second);
      std::fflush(stdout);
    }
    if (!dev.is_cuda() || !ba::HaveAssemblyKernel())
      std::printf("  %-24s n/a (needs CUDA tensors and a D3FLOW_WITH_CUDA build)\n", Name(ba::Backend::kSparseKernel));
    for (auto backend : {ba::Backend::kSparseATen, ba::Backend::kSparseKernel}) {
      if (backend == ba::Backend::kSparseKernel && !(dev.is_cuda() && ba::HaveAssemblyKernel())) continue;
      torch::NoGradGuard ng;
      auto r = Time(dev, a.repeats, [&] {
        ba::MotionOnlyBAStep(p.target, p.weight, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts, backend);
      });
      std::printf("  %-24s motion-only step:   %9.2f ms, peak %8.1f MiB\n", Name(backend), r.first, r.second);
    }
    if (a.grad) {
      for (auto backend : {ba::Backend::kDenseReference, ba::Backend::kSparseATen}) {
        if (backend == ba::Backend::kDenseReference && a.skip_dense) continue;
        auto r = Time(dev, a.repeats, [&] {
          auto t = p.target.detach().set_requires_grad(true), wt = p.weight.detach().set_requires_grad(true);
          auto out = ba::DenseBAStep(t, wt, p.eta, p.poses, p.disps, p.intrinsics, p.ii, p.jj, opts, backend);
          (out.first.sum() + out.second.sum()).backward();
        });
        std::printf("  %-24s step forward+backward: %9.2f ms, peak %8.1f MiB\n", Name(backend), r.first, r.second);
      }
    }
    std::fflush(stdout);
  }
  return 0;
}

Registrar reg{"bench-ba", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<BenchBaArgs>();
                auto* sub = app.add_subcommand(
                    "bench-ba", "Time one DBA step: dense-E reference vs sparse (ATen) vs sparse (CUDA kernel)");
                sub->add_option("--device", a->device, "auto | cpu | cuda");
                sub->add_option("--dtype", a->dtype, "float32 | float64");
                sub->add_option("--size", a->size, "HxW of the 1/8-resolution maps (30x40 = 240x320 / 8)");
                sub->add_option("--repeats", a->repeats, "Timed steps (after one warm-up)");
                sub->add_flag("--grad", a->grad, "Also time forward+backward of the differentiable backends");
                sub->add_flag("--skip-dense", a->skip_dense, "Skip the dense-E reference");
                sub->callback([fn, a] { *fn = [a] { return RunBenchBa(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
