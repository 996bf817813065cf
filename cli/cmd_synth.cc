// `d3flow synth`: procedural textured rooms/streets with moving objects, written as TartanAir (static) or
// PointOdyssey (dynamic) folders with exact ground truth (docs/data.md).
#if defined(D3FLOW_DATALOADER_AVAILABLE) && defined(D3FLOW_DATALOADER_HAS_OPENCV)
#include <CLI/CLI.hpp>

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
  std::string out, layout = "auto", scene = "room";
  data::SynthOptions o;
  int sequences = 1;
  bool mono = false, png = false, quiet = false;
  uint64_t seed = 0;
};

int RunSynth(SynthArgs a) {
  if (a.scene == "room")
    a.o.scene = data::SynthOptions::Scene::kRoom;
  else if (a.scene == "street")
    a.o.scene = data::SynthOptions::Scene::kStreet;
  else
    throw InvalidArgument(OptionError("synth", "--scene", a.scene, "room | street"));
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
  for (int k = 0; k < a.sequences; ++k) {
    data::SynthOptions o = a.o;
    o.seed = a.seed + uint64_t(k);
    char name[64];
    std::snprintf(name, sizeof(name), "seq_%03d", k);
    const std::string dir = a.sequences == 1 ? a.out : a.out + "/" + name;
    w.progress = [&](int, int) { bar.Increment(); };
    data::WriteSynthDataset(data::SynthScene(o), dir, w);
  }
  bar.Finish();
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const int64_t n = int64_t(a.sequences) * a.o.num_frames;
  std::printf("synth: %lld frames (%dx%d, %s, %s layout) in %.2f s = %.1f frames/s -> %s\n", (long long)n, a.o.width,
              a.o.height, a.o.stereo ? "stereo" : "mono", data::DatasetKindName(w.layout).c_str(), s, n / s,
              a.out.c_str());
  return 0;
}

Registrar reg{"synth", [](CLI::App& app, CommandFn* fn) {
                auto args = std::make_shared<SynthArgs>();
                auto* sub = app.add_subcommand("synth", "Generate a synthetic dataset with exact ground truth");
                sub->add_option("out", args->out, "Output folder")->required();
                sub->add_option("--layout", args->layout, "tartanair | pointodyssey | auto (dynamic -> pointodyssey)");
                sub->add_option("--scene", args->scene, "room | street");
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
