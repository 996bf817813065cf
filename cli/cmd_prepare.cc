// `d3flow prepare <tartanair|pointodyssey> <path> --out shard.h5 ...`: dataset -> HDF5 training shard.
#if defined(D3FLOW_DATALOADER_AVAILABLE) && defined(D3FLOW_DATALOADER_HAS_OPENCV)
#include <CLI/CLI.hpp>

#include <cstdio>

#include "cli/commands.h"
#ifdef D3FLOW_DINO_PRIOR_AVAILABLE
#include "dataloader/dino_prior.h"
#endif
#include "common/error.h"
#include "dataloader/prepare.h"

namespace d3flow {
namespace cli {
namespace {

struct PrepareArgs {
  std::string kind, input, out, prior = "object", resize;
  std::string dino_weights, dino_device = "auto";
  data::PrepareOptions o;
  bool no_gt = false, quiet = false;
};

int RunPrepareCmd(PrepareArgs a) {
  a.o.kind = data::ParseDatasetKind(a.kind);
  a.o.input = a.input;
  a.o.output = a.out;
  a.o.prior = a.prior;
  if (!a.resize.empty()) data::ParseResize(a.resize, "--resize", &a.o.width, &a.o.height);
  a.o.write_ground_truth = !a.no_gt;
  a.o.progress = !a.quiet;
#ifdef D3FLOW_DINO_PRIOR_AVAILABLE
  if (a.prior == "dino") {  // registered before RunPrepare: Validate() builds the provider
    data::DinoPriorOptions d;
    d.weights = a.dino_weights;
    d.device = a.dino_device;
    data::RegisterDinoPrior(d);
  }
#endif
  const data::PrepareStats st = data::RunPrepare(a.o);
  std::printf("prepare: %d sequences, %lld frames, %lld pairs in %.2f s = %.1f frames/s -> %s\n", st.sequences,
              (long long)st.frames, (long long)st.pairs, st.seconds, st.frames_per_second, a.out.c_str());
  return 0;
}

Registrar reg{"prepare", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<PrepareArgs>();
                auto* sub = app.add_subcommand("prepare", "Decode, resize, prior masks, pair selection -> HDF5 shard");
                sub->add_option("kind", a->kind, "tartanair | pointodyssey | tum | euroc | kitti | vkitti2")->required();
                sub->add_option("path", a->input, "A sequence folder or a folder holding several")->required();
                sub->add_option("--out", a->out, "Output shard (.h5); written atomically")->required();
                sub->add_option("--prior", a->prior, "object | saliency | dino (when registered)");
                sub->add_option("--resize", a->resize, "WxH, e.g. 320x240 (default: keep)");
                sub->add_option("--dino-weights", a->dino_weights,
                                "DINO checkpoint (e.g. dino_deitsmall8_pretrain.pth) for --prior dino");
                sub->add_option("--dino-device", a->dino_device, "auto | cpu | cuda[:N] for --prior dino");
                sub->add_option("--window", a->o.pairs.window, "Pair-selection window N (frames)");
                sub->add_option("--flow-lo", a->o.pairs.flow_lo, "Minimum mean sparse flow of a pair (px)");
                sub->add_option("--flow-hi", a->o.pairs.flow_hi, "Maximum mean sparse flow of a pair (px)");
                sub->add_option("--min-inliers", a->o.pairs.min_inliers, "Essential-matrix inliers needed");
                sub->add_option("--min-parallax", a->o.pairs.min_parallax_deg, "Median parallax needed (deg)");
                sub->add_option("--jobs", a->o.jobs, "Sequences processed in parallel (0 = all cores)");
                sub->add_option("--image-codec", a->o.image_codec,
                                "raw (deflated u8, shard format 1) | jpeg (shard format 2, smaller)");
                sub->add_option("--jpeg-quality", a->o.jpeg_quality, "JPEG quality 1..100 for --image-codec jpeg");
                sub->add_option("--deflate", a->o.deflate_level, "Deflate level 0..9 of masks/raw images/gt");
                sub->add_flag("--no-gt", a->no_gt, "Do not store ground truth under gt/");
                sub->add_flag("--gt-half", a->o.gt_half,
                              "Store gt/depth and gt/flow as float16 (half the size; readers see float32)");
                sub->add_flag("--quiet", a->quiet, "No progress bar");
                sub->callback([fn, a] { *fn = [a] { return RunPrepareCmd(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
#endif
