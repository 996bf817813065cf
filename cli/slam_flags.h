// The SLAM's speed and precision flags shared by `d3flow eval` and `d3flow bench-slam` (SlamOptions::amp,
// fused_projection, cuda_graphs, encoder_graphs, cudnn_benchmark, corr_half, net_dtype, channels_last, ba_graphs,
// frontend_corr, dba_fused) and --alt-corr-kernel (process-wide, not a SlamOptions field: ops::SetAltCorrLevelsKernel):
// one definition of their names, defaults, allowed values and the way they reach SlamOptions, so the two commands
// agree. (`d3flow serve --net-dtype` is not one of them: it has no default and goes to the runner as a setting.)
#pragma once

#include <CLI/CLI.hpp>

#include <string>

#include "common/error.h"
#include "core/ops/correlation.h"
#include "core/slam/options.h"

namespace d3flow {
namespace cli {

// The flags as given (strings, so that CLI11 checks them against the allowed values and shows the defaults).
struct SlamSpeedFlags {
  std::string amp = "off";               // SlamOptions::amp: off | fp16 | bf16
  std::string fused_projection = "on";   // SlamOptions::fused_projection: on | off
  std::string cuda_graphs = "off";       // SlamOptions::cuda_graphs: on | off
  std::string encoder_graphs = "auto";   // SlamOptions::encoder_graphs: auto | on | off
  std::string cudnn_benchmark = "off";   // SlamOptions::cudnn_benchmark: on | off
  std::string corr_half = "off";         // SlamOptions::corr_half: on | off
  std::string net_dtype = "auto";        // SlamOptions::net_dtype: auto | float32 | float16 | bfloat16
  std::string channels_last = "off";     // SlamOptions::channels_last: on | off
  std::string ba_graphs = "off";         // SlamOptions::ba_graphs: on | off
  std::string frontend_corr = "auto";    // SlamOptions::frontend_corr: auto | alt | volume | hybrid
  std::string dba_fused = "off";         // SlamOptions::dba_fused: on | off
  // The CUDA kernel of the on-the-fly correlation lookup (ops::AltCorrLevels): warp (default) | tiled. Process-wide,
  // set by ApplyTo; CUDA only: on the CPU the lookup is the CPU kernel whatever the value (a documented no-op).
  std::string alt_corr_kernel = "warp";

  // --amp fp16 on a non-CUDA device: InvalidArgument "<command>: --amp fp16 needs --device cuda ...", before
  // anything runs.
  void CheckDevice(const std::string& command, const std::string& device) const {
    if (amp == "fp16" && device.rfind("cuda", 0) != 0)
      throw InvalidArgument(command + ": --amp fp16 needs --device cuda (the CPU's autocast has no float16): use "
                                      "--amp bf16 or off on the CPU");
  }

  void ApplyTo(slam::SlamOptions* s) const {
    s->amp = amp;
    s->fused_projection = fused_projection == "on";
    s->cuda_graphs = cuda_graphs == "on";
    s->encoder_graphs = encoder_graphs;
    s->cudnn_benchmark = cudnn_benchmark == "on";
    s->corr_half = corr_half == "on";
    s->net_dtype = net_dtype;
    s->channels_last = channels_last == "on";
    s->ba_graphs = ba_graphs == "on";
    s->frontend_corr = frontend_corr;
    s->dba_fused = dba_fused == "on";
    ops::SetAltCorrLevelsKernel(alt_corr_kernel);  // not a SlamOptions field: the op's process-wide choice
  }
};

// --alt-corr-kernel warp|tiled (default warp), also registered by `d3flow bench-net`; the caller passes the value to
// ops::SetAltCorrLevelsKernel.
inline void AddAltCorrKernelFlag(CLI::App* cmd, std::string* value) {
  cmd->add_option("--alt-corr-kernel", *value,
                  "The CUDA kernel of the on-the-fly correlation lookup (the alt pyramid's, every level of every edge "
                  "in one launch): warp (default: one warp per edge and source pixel, a shuffle reduction per tap) | "
                  "tiled (one block per 4x8 tile of source pixels, the target features of the tile's windows staged "
                  "through shared memory; float32 arithmetic, float64 keeps warp); equal to rounding; not yet "
                  "measured on a GPU; CUDA only, no effect on the CPU (ops::SetAltCorrLevelsKernel, docs/slam.md)")
      ->capture_default_str()
      ->check(CLI::IsMember({"warp", "tiled"}));
}

// The help of the flags each command words for itself (what the setting means for that command's output).
struct SlamSpeedHelp {
  std::string fused_projection, cuda_graphs, ba_graphs;
};

// Registers --fused-projection, --cuda-graphs, --encoder-graphs, --cudnn-benchmark, --corr-half, --net-dtype,
// --channels-last, --ba-graphs, --frontend-corr, --dba-fused and --alt-corr-kernel, in that order, with their defaults shown. --amp stays
// with each command (its help and whether it shows the default differ); it is read from f->amp all the same.
inline void AddSlamSpeedFlags(CLI::App* cmd, SlamSpeedFlags* f, const SlamSpeedHelp& help) {
  auto on_off = [cmd](const std::string& name, std::string* value, const std::string& text) {
    cmd->add_option(name, *value, text)->capture_default_str()->check(CLI::IsMember({"on", "off"}));
  };
  on_off("--fused-projection", &f->fused_projection, help.fused_projection);
  on_off("--cuda-graphs", &f->cuda_graphs, help.cuda_graphs);
  cmd->add_option("--encoder-graphs", f->encoder_graphs,
                  "The encoder pass of each new frame and the motion filter's flow estimate through CUDA graphs "
                  "captured on the first frame of a shape and replayed (on; CUDA only) or eager (off); auto (default): "
                  "on for --device cuda without --amp, else off (SlamOptions::encoder_graphs, docs/slam.md)")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "on", "off"}));
  on_off("--cudnn-benchmark", &f->cudnn_benchmark,
         "cuDNN's autotuner for the convolutions (on: every new input shape is timed once over cuDNN's algorithms, "
         "the fastest kept; process-wide) or its heuristic choice (off, default); CUDA only "
         "(SlamOptions::cudnn_benchmark)");
  on_off("--corr-half", &f->corr_half,
         "The update's correlation lookup on float16 feature levels, float32 arithmetic (on) or float32 levels (off, "
         "default) (SlamOptions::corr_half)");
  cmd->add_option("--net-dtype", f->net_dtype,
                  "The network's own dtype for inference, weights converted once (not autocast): auto (default: "
                  "float16 on CUDA without --amp, else float32) | float32 | float16 (CUDA) | bfloat16 "
                  "(SlamOptions::net_dtype)")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "float32", "float16", "bfloat16"}));
  on_off("--channels-last", &f->channels_last,
         "The network's convolution weights in channels-last (NHWC) layout for cuDNN (on) or NCHW (off, default); "
         "CUDA only (SlamOptions::channels_last)");
  on_off("--ba-graphs", &f->ba_graphs, help.ba_graphs);
  cmd->add_option("--frontend-corr", f->frontend_corr,
                  "The frontend's correlation: recomputed from the feature maps at every update (alt) or each "
                  "edge's all-pairs volume pyramid built once and looked up (volume, DROID-SLAM's frontend; "
                  "~(H/8 W/8)^2 * 4/3 * 4 bytes per edge: 7.6 MB at 240x320, 48 MB at 240x808) or level 0 "
                  "recomputed and levels 1..3 stored per edge (hybrid: 1.8 MB at 240x320, 11.6 MB at 240x808; "
                  "CPU-tested only, not measured on a GPU yet); auto (default): "
                  "volume up to 16 MiB per edge (240x320 and below), else alt; the backend and filler stay alt "
                  "(SlamOptions::frontend_corr, docs/slam.md)")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "alt", "volume", "hybrid"}));
  on_off("--dba-fused", &f->dba_fused,
         "The DBA's steps (frontend and backend) through the fused step: a few custom CUDA kernels per step instead "
         "of ~450 ATen ops, the same arithmetic in host loops on the CPU (on), or the ATen step (off, default); equal "
         "to rounding; not yet measured on a GPU (SlamOptions::dba_fused, docs/slam.md)");
  AddAltCorrKernelFlag(cmd, &f->alt_corr_kernel);
}

}  // namespace cli
}  // namespace d3flow
