// `d3flow mask-iou`: the network's dynamic mask M_d against object masks (DAVIS) -- one inference forward per
// clip, IoU per sequence (trainer/mask_iou.h). Ground truth is read by the measurement only.
// d3flow-cli-requires: d3flow_trainer
//
//   d3flow prepare images DAVIS/JPEGImages/480p --out davis_masks.h5 --resize 320x176 --prior saliency
//   d3flow mask-iou --shard davis_masks.h5 --weights models/d3flow_h200_run16a.pt --iters 10 --csv iou.csv
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>

#include "cli/commands.h"
#include "cli/train_flags.h"
#include "common/error.h"
#include "trainer/mask_iou.h"

namespace d3flow {
namespace cli {
namespace {

struct MaskIouCommandOptions {
  train::MaskIouOptions o;
  std::string crop, csv;
};

std::string Num(double v) {
  if (std::isnan(v)) return "n/a";
  char b[32];
  std::snprintf(b, sizeof(b), "%.3f", v);
  return b;
}

int RunMaskIouCommand(MaskIouCommandOptions& c) {
  if (!c.crop.empty()) ParseCrop("--crop", c.crop, &c.o.clip.width, &c.o.clip.height);
  const train::MaskIouResult r = train::RunMaskIou(c.o);
  std::printf("mask-iou on %s (%s, weights %s, %lld iterations, %d-frame clips); ground-truth reads by the clip "
              "loader: %lld\n",
              c.o.shard.c_str(), r.device.c_str(), c.o.weights.empty() ? "random" : c.o.weights.c_str(),
              static_cast<long long>(c.o.model.iters), c.o.clip.frames, static_cast<long long>(r.gt_reads_by_loader));
  std::printf("| sequence | clips | IoU of M_d < 0.5 vs the object mask | predicted dynamic | GT dynamic |\n");
  std::printf("|---|---|---|---|---|\n");
  for (const auto& s : r.sequences)
    std::printf("| %s | %d | %s | %.3f | %.3f |\n", s.name.c_str(), s.clips, Num(s.iou).c_str(),
                s.predicted_fraction, s.gt_fraction);
  std::printf("mean IoU over %zu sequences %s, pooled IoU %s\n", r.sequences.size(), Num(r.mean_iou).c_str(),
              Num(r.pooled_iou).c_str());
  if (!c.csv.empty()) {
    std::ofstream f(c.csv);
    if (!f) throw IoError(c.csv, "cannot write the CSV");
    f << "sequence,clips,iou,predicted_fraction,gt_fraction\n";
    for (const auto& s : r.sequences)
      f << s.name << "," << s.clips << "," << s.iou << "," << s.predicted_fraction << "," << s.gt_fraction << "\n";
    f << "mean,," << r.mean_iou << ",,\npooled,," << r.pooled_iou << ",,\n";
  }
  return 0;
}

Registrar reg{"mask-iou", [](CLI::App& app, CommandFn* fn) {
  auto opts = std::make_shared<MaskIouCommandOptions>();
  train::MaskIouOptions& o = opts->o;
  CLI::App* cmd = app.add_subcommand("mask-iou", "IoU of the network's dynamic mask M_d with object masks (DAVIS)");
  cmd->add_option("--shard", o.shard, "Shard with gt/dynamic_mask (prepare images on DAVIS: docs/data.md)")->required();
  cmd->add_option("--weights", o.weights, "Network or training checkpoint (empty: random weights)");
  cmd->add_option("--model", o.model.kind, "d3flow | tiny");
  cmd->add_option("--iters", o.model.iters, "Update iterations per forward");
  cmd->add_option("--frames", o.clip.frames, "Frames per clip");
  cmd->add_option("--crop", opts->crop, "Centre crop WxH (multiples of 8; default: the shard size)");
  cmd->add_option("--clips", o.clips_per_sequence, "Clips per sequence (spread over its clip starts)");
  cmd->add_option("--device", o.device, "auto | cpu | cuda");
  cmd->add_option("--threads", o.threads, "Torch intra-op threads (0 = default)");
  cmd->add_option("--csv", opts->csv, "Write the table as CSV");
  cmd->add_flag("!--no-progress", o.progress, "No progress line");
  cmd->callback([opts, fn] { *fn = [opts] { return RunMaskIouCommand(*opts); }; });
}};

}  // namespace
}  // namespace cli
}  // namespace d3flow
