// `d3flow bench dino`: DINO prior throughput (frames/s) on CPU and GPU: ViT key extraction and the whole mask
// (features + k-means + upsampling), batch and online modes.
// d3flow-cli-requires: d3flow_dino
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <memory>
#include <string>

#include <torch/torch.h>

#include "cli/commands.h"
#include "common/error.h"
#include "core/dino/foreground.h"
#include "core/dino/vit.h"

namespace d3flow {
namespace cli {
namespace {

struct BenchDinoArgs {
  std::string arch = "vit_small8";
  std::string weights;  // optional: timings do not depend on the values
  std::string devices = "cpu,cuda";
  int width = 320, height = 240;
  int batch = 8;
  int cpu_frames = 2, gpu_frames = 64;
  int stride = 0;
};

double Seconds(const std::chrono::steady_clock::time_point& t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void Sync(const c10::Device& d) {
  if (d.is_cuda()) torch::cuda::synchronize(d.index());
}

void BenchOne(const BenchDinoArgs& a, const c10::Device& dev) {
  torch::NoGradGuard ng;
  dino::DinoVit model = a.weights.empty() ? dino::DinoVit(dino::VitConfig::FromName(a.arch)) : dino::LoadDinoVit(a.weights);
  dino::DinoMaskOptions mo;
  mo.batch_size = a.batch;
  mo.stride = a.stride;
  dino::DinoForeground fg(model, mo, dev);
  const int frames = dev.is_cuda() ? a.gpu_frames : a.cpu_frames;
  const int n = std::max(1, frames);
  const at::Tensor rgb = torch::randint(0, 256, {n, a.height, a.width, 3}, torch::kUInt8);
  const at::Tensor rgb_dev = rgb.to(dev);
  // Warm-up (CUDA context, cuBLAS handles, allocator).
  fg.Extract(rgb_dev.slice(0, 0, std::min(n, a.batch)));
  Sync(dev);
  auto t0 = std::chrono::steady_clock::now();
  const auto f = fg.Extract(rgb_dev);
  Sync(dev);
  const double t_feat = Seconds(t0);
  t0 = std::chrono::steady_clock::now();
  fg.SegmentFrames(rgb, a.height, a.width);
  Sync(dev);
  const double t_batch = Seconds(t0);
  const int n_online = std::min(n, dev.is_cuda() ? 32 : 2);
  fg.Reset();
  t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < n_online; ++i) fg.AddFrame(rgb[i], a.height, a.width);
  Sync(dev);
  const double t_online = Seconds(t0);
  std::printf("  %-8s ViT keys (batch %d):            %9.2f frames/s  (%d frames, grid %dx%d, %lld descriptors)\n",
              dev.str().c_str(), a.batch, n / t_feat, n, f.grid_w, f.grid_h, (long long)f.keys.size(1));
  std::printf("  %-8s masks, one k-means per batch:   %9.2f frames/s\n", dev.str().c_str(), n / t_batch);
  std::printf("  %-8s masks, online (prior provider): %9.2f frames/s  (%d frames, window %d)\n", dev.str().c_str(),
              n_online / t_online, n_online, mo.window_frames);
}

int RunBenchDino(const BenchDinoArgs& a) {
  if (a.width < 16 || a.height < 16) throw InvalidArgument("bench dino: --width/--height must be >= 16");
  std::printf("bench dino: %s, %dx%d, torch %s, %d CPU threads\n", a.arch.c_str(), a.width, a.height, TORCH_VERSION,
              at::get_num_threads());
  std::string rest = a.devices;
  while (!rest.empty()) {
    const size_t c = rest.find(',');
    const std::string d = rest.substr(0, c);
    rest = c == std::string::npos ? "" : rest.substr(c + 1);
    if (d == "cuda" && !torch::cuda::is_available()) {
      std::printf("  cuda     not available (CPU-only build or no GPU)\n");
      continue;
    }
    BenchOne(a, dino::ParseDevice(d));
  }
  return 0;
}

// `bench` groups benchmarks: reuse the group when another command made it.
CLI::App* BenchGroup(CLI::App& app) {
  auto found = app.get_subcommands([](CLI::App* s) { return s->get_name() == "bench"; });
  if (!found.empty()) return found.front();
  auto* g = app.add_subcommand("bench", "Benchmarks");
  g->require_subcommand(1);
  return g;
}

Registrar reg{"bench dino", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<BenchDinoArgs>();
                auto* sub = BenchGroup(app)->add_subcommand("dino", "DINO prior throughput on CPU and GPU (frames/s)");
                sub->add_option("--arch", a->arch, "vit_small8 | vit_small16 (random weights unless --weights)");
                sub->add_option("--weights", a->weights, "DINO checkpoint (optional; timings do not depend on it)");
                sub->add_option("--devices", a->devices, "Comma list of cpu, cuda, cuda:N");
                sub->add_option("--width", a->width, "Frame width");
                sub->add_option("--height", a->height, "Frame height");
                sub->add_option("--batch", a->batch, "Frames per ViT forward");
                sub->add_option("--cpu-frames", a->cpu_frames, "Frames timed on the CPU");
                sub->add_option("--gpu-frames", a->gpu_frames, "Frames timed on the GPU");
                sub->add_option("--stride", a->stride, "Patch stride (0 = patch size; 4 = Amir et al.)");
                sub->callback([fn, a] { *fn = [a] { return RunBenchDino(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
