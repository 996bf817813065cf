// `d3flow synth`: procedural textured rooms/streets with moving objects, written as TartanAir (static) or
// PointOdyssey (dynamic) folders with exact ground truth (docs/data.md).
#if defined(D3FLOW_DATALOADER_AVAILABLE)
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <thread>

#include "cli/commands.h"
#include "common/error.h"
#include "common/progress.h"
#include "dataloader/synth_io.h"

namespace d3flow {
namespace cli {
namespace {

struct SynthArgs {
  std::string out, layout = "auto", scene = "room", motion = "default", preset = "none";
  data::SynthOptions o;
  int sequences = 1;
  bool mono = false, png = false, quiet = false, randomize = false, verbose = false;
  uint64_t seed = 0;
};

int RunSynth(SynthArgs a) {
  a.o.scene = data::ParseSynthScene(a.scene);
  a.o.motion = data::ParseSynthMotion(a.motion);
  if (a.preset != "none" && a.preset != "diverse" && a.preset != "driving")
    throw InvalidArgument(OptionError("synth", "--preset", a.preset, "none | diverse | driving"));
  const bool drawn = a.preset != "none" || a.randomize;  // every option drawn per sequence
  if (a.randomize) a.preset = "diverse";
  a.o.mover_size_hi = std::max(a.o.mover_size_hi, a.o.mover_size_lo);
  a.o.mover_speed_hi = std::max(a.o.mover_speed_hi, a.o.mover_speed_lo);
  a.o.stereo = !a.mono;
  if (a.o.threads <= 0) a.o.threads = int(std::max(1u, std::thread::hardware_concurrency()));
  data::SynthWriteOptions w;
  if (a.layout == "auto")
    w.layout = a.o.num_dynamic_objects > 0 ? data::DatasetKind::kPointOdyssey : data::DatasetKind::kTartanAir;
  else
    w.layout = data::ParseDatasetKind(a.layout);
  w.png_rgb = a.png;
  if (a.sequences < 1) throw InvalidArgument(OptionError("synth", "--sequences", std::to_string(a.sequences), ">= 1"));
  a.o.Validate();
  ProgressBar bar("synth", int64_t(a.sequences) * a.o.num_frames, !a.quiet);
  const auto t0 = std::chrono::steady_clock::now();
  int dynamic_sequences = 0;
  for (int k = 0; k < a.sequences; ++k) {
    data::SynthOptions o = a.o;
    o.seed = a.seed + uint64_t(k);
    // --preset diverse: every diversity option drawn from the sequence's seed (same seed, same scene).
    // --preset driving: the same draws, then fast forward driving in streets / outdoors.
    if (a.preset == "diverse") o = data::RandomizeSynthOptions(a.o, o.seed);
    if (a.preset == "driving") o = data::RandomizeDrivingOptions(a.o, o.seed);
    char name[64];
    std::snprintf(name, sizeof(name), "seq_%03d", k);
    const std::string dir = a.sequences == 1 ? a.out : a.out + "/" + name;
    w.progress = [&](int, int) { bar.Increment(); };
    data::SynthWriteOptions wk = w;
    if (a.layout == "auto")
      wk.layout = o.num_dynamic_objects > 0 ? data::DatasetKind::kPointOdyssey : data::DatasetKind::kTartanAir;
    dynamic_sequences += o.num_dynamic_objects > 0;
    if (drawn && a.verbose)
      std::fprintf(stderr, "synth %s: seed %llu scene=%s motion=%s speed=%.2f focal=%.2f movers=%d blur=%d exposure=%.2f/%.2f light=%d tex=%d\n",
                   name, (unsigned long long)o.seed, data::SynthSceneName(o.scene).c_str(),
                   data::SynthMotionName(o.motion).c_str(), o.motion_scale, o.focal_scale, o.num_dynamic_objects, o.blur_samples,
                   o.exposure_amp, o.exposure_drift, int(o.moving_light), int(o.texture_variety));
    data::WriteSynthDataset(data::SynthScene(o), dir, wk);
  }
  bar.Finish();
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const int64_t n = int64_t(a.sequences) * a.o.num_frames;
  const std::string layout = a.layout == "auto" && drawn ? std::string("auto")
                                                                         : data::DatasetKindName(w.layout);
  std::printf("synth: %lld frames (%dx%d, %s, %s layout%s) in %.2f s = %.1f frames/s -> %s\n", (long long)n,
              a.o.width, a.o.height, a.o.stereo ? "stereo" : "mono", layout.c_str(),
              drawn ? (", preset " + a.preset + ", " + std::to_string(dynamic_sequences) + "/" +
                                       std::to_string(a.sequences) + " sequences with movers").c_str()
                                    : "",
              s, n / s, a.out.c_str());
  return 0;
}

Registrar reg{"synth", [](CLI::App& app, CommandFn* fn) {
                auto args = std::make_shared<SynthArgs>();
                auto* sub = app.add_subcommand("synth", "Generate a synthetic dataset with exact ground truth");
                sub->add_option("out", args->out, "Output folder")->required();
                sub->add_option("--layout", args->layout, "tartanair | pointodyssey | auto (dynamic -> pointodyssey)");
                sub->add_option("--scene", args->scene, "room | street | outdoor");
                sub->add_option("--motion", args->motion, "Camera path: default | forward | handheld | rotation");
                sub->add_option("--focal-scale", args->o.focal_scale, "fx, fy = TartanAir's rule x this (default 1)");
                sub->add_option("--exposure-amp", args->o.exposure_amp, "Relative gain oscillation over the sequence");
                sub->add_option("--exposure-drift", args->o.exposure_drift, "Log-gain change over the sequence");
                sub->add_flag("--moving-light", args->o.moving_light, "A point light moving through the scene");
                sub->add_option("--blur-samples", args->o.blur_samples, "Motion blur: odd sub-frame count (1 = off)");
                sub->add_option("--shutter", args->o.shutter, "Motion blur: shutter open fraction of a frame");
                sub->add_option("--mover-size", args->o.mover_size_lo, "Mover size factor, low end");
                sub->add_option("--mover-size-max", args->o.mover_size_hi, "Mover size factor, high end");
                sub->add_option("--mover-speed", args->o.mover_speed_lo, "Mover speed factor, low end");
                sub->add_option("--mover-speed-max", args->o.mover_speed_hi, "Mover speed factor, high end");
                sub->add_flag("--texture-variety", args->o.texture_variety, "Per-surface texture styles");
                sub->add_option("--preset", args->preset,
                                "none | diverse (every diversity option drawn from each sequence's seed) | driving (the "
                                "same draws, then fast forward driving in streets/outdoors: 0.35-1.5 m per frame)");
                sub->add_flag("--randomize", args->randomize, "Same as --preset diverse");
                sub->add_flag("--verbose", args->verbose, "Print each sequence's drawn options (stderr)");
                sub->add_option("--width", args->o.width, "Image width");
                sub->add_option("--height", args->o.height, "Image height");
                sub->add_option("--frames", args->o.num_frames, "Frames per sequence");
                sub->add_option("--static-objects", args->o.num_static_objects, "Static boxes");
                sub->add_option("--dynamic-objects", args->o.num_dynamic_objects, "Independently moving boxes");
                sub->add_option("--seed", args->seed, "Random seed (same seed, same bytes)");
                sub->add_option("--sequences", args->sequences, "Number of sequences (seeds seed..seed+n-1)");
                sub->add_option("--baseline", args->o.baseline, "Stereo baseline in metres");
                sub->add_option("--motion-scale", args->o.motion_scale, "Camera/object speed multiplier");
                sub->add_option("--threads", args->o.threads, "Render threads (0 = all cores)")->default_val(0);
                sub->add_flag("--mono", args->mono, "No right images");
                sub->add_flag("--png", args->png, "PointOdyssey layout: PNG instead of JPEG RGB");
                sub->add_flag("--quiet", args->quiet, "No progress bar");
                sub->callback([fn, args] { *fn = [args] { return RunSynth(*args); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
#endif
