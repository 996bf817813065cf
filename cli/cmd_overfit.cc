// `d3flow overfit`: the learnability probe -- the self-supervised objective on ONE clip, measured against the
// shard's ground truth every step (static-flow EPE, pose error of the DBA output, dynamic-mask IoU). The trainer
// side never reads ground truth; only the measurement does (trainer/overfit.h).
// d3flow-cli-requires: d3flow_trainer
//
//   d3flow overfit --shard clip.h5 --steps 300 --iters 10 --crop 224x160 --device cuda --log overfit.csv
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <string>

#include "cli/commands.h"
#include "cli/train_flags.h"
#include "common/error.h"
#include "trainer/overfit.h"

namespace d3flow {
namespace cli {
namespace {

struct OverfitCommandOptions {
  train::OverfitOptions o;
  std::string shard, variant = "full", crop, init_translation = "flow";
};

void PrintMeasure(const char* label, const train::LearnMeasure& m) {
  std::printf("%-10s static-flow EPE %.3f px (1/8 grid) = %.2f px (image), %lld px; pose error %.3f deg, %.4f m "
              "(%.1f %% of |t|); mask IoU %s (dynamic share %.3f; mean M_d on movers %.3f, elsewhere %.3f; |F_d| on "
              "movers %.3f px, elsewhere %.3f px, M_art IoU %.3f; |T - F_s| on movers %.3f px, elsewhere %.3f px, "
              "IoU %.3f; static-flow EPE on the movers %.2f px); flow magnitude x%.3f of GT\n",
              label, m.epe8, m.epe_px, static_cast<long long>(m.pixels), m.rot_deg, m.trans_m, 100.0 * m.trans_rel,
              std::isnan(m.mask_iou) ? "n/a" : std::to_string(m.mask_iou).c_str(), m.dynamic_fraction,
              m.mask_mean_dynamic, m.mask_mean_static, m.fd_mean_dynamic, m.fd_mean_static, m.art_iou,
              m.tres_mean_dynamic, m.tres_mean_static, m.target_art_iou, m.static_epe_movers_px, m.flow_ratio);
}

int RunOverfitCommand(OverfitCommandOptions& c) {
  train::OverfitOptions& o = c.o;
  o.shards = {train::ShardSpec::Parse(c.shard)};
  o.loss_options.variant = losses::ParseVariant(c.variant);
  o.clip.init_translation = ParseInitTranslation(c.init_translation);
  if (!c.crop.empty()) ParseCrop("--crop", c.crop, &o.clip.width, &o.clip.height);
  train::OverfitResult r = train::RunOverfit(o);
  std::printf("overfit on %s, device %s, %.3f s/step, ground-truth reads by the training loader: %lld\n",
              c.shard.c_str(), r.device.c_str(), r.seconds_per_step, static_cast<long long>(r.gt_reads_by_training));
  PrintMeasure("init", r.init);
  if (!r.records.empty()) {
    PrintMeasure("first", r.records.front().m);
    PrintMeasure("last", r.records.back().m);
    // The best step, by EPE: a run whose last step regressed still shows what it reached.
    size_t best = 0;
    for (size_t i = 0; i < r.records.size(); ++i)
      if (r.records[i].m.epe8 < r.records[best].m.epe8) best = i;
    char label[32];
    std::snprintf(label, sizeof(label), "best@%lld", static_cast<long long>(r.records[best].step));
    PrintMeasure(label, r.records[best].m);
    std::printf("loss first %.5f last %.5f\n", r.records.front().loss, r.records.back().loss);
  }
  return 0;
}

Registrar reg{"overfit", [](CLI::App& app, CommandFn* fn) {
  auto opts = std::make_shared<OverfitCommandOptions>();
  train::OverfitOptions& o = opts->o;
  CLI::App* cmd = app.add_subcommand(
      "overfit", "Learnability probe: train on one clip, measure static-flow EPE / pose error / mask IoU vs GT");
  cmd->add_option("--shard", opts->shard, "Shard with ground truth (gt/ is read by the measurements only)")
      ->required();
  cmd->add_option("--clip", o.clip_index, "Global sample index of the clip (sampler order)");
  cmd->add_option("--variant", opts->variant, "Loss ablation: sf | df | full");
  cmd->add_option("--model", o.model.kind, "d3flow | tiny");
  cmd->add_option("--iters", o.model.iters, "Update iterations per forward");
  cmd->add_option("--frames", o.clip.frames, "Frames per clip");
  cmd->add_option("--crop", opts->crop, "Centre crop WxH (multiples of 8; default: shard size)");
  cmd->add_option("--steps", o.steps, "Optimiser steps");
  cmd->add_option("--lr", o.lr, "Max learning rate (cosine OneCycle)");
  cmd->add_option("--pct-start", o.pct_start, "OneCycle warm-up share of the steps (default 0.05)");
  cmd->add_option("--clip-grad", o.clip_grad, "Gradient norm clip");
  cmd->add_option("--measure-every", o.measure_every, "Measure every k steps");
  cmd->add_option("--init", o.init, "Start from a checkpoint (training or network checkpoint)");
  AddObjectiveFlags(cmd, &o.loss_options, &o.model, &opts->init_translation);
  cmd->add_option("--device", o.device, "auto | cpu | cuda");
  cmd->add_option("--seed", o.seed, "Model init seed");
  cmd->add_option("--threads", o.threads, "Torch intra-op threads (0 = default)");
  cmd->add_option("--log", o.log_csv, "CSV of the measured steps (loss terms, EPE, pose error, IoU)");
  cmd->add_flag("!--no-progress", o.progress, "No progress line");
  cmd->callback([opts, fn] { *fn = [opts] { return RunOverfitCommand(*opts); }; });
}};

}  // namespace
}  // namespace cli
}  // namespace d3flow
