// `d3flow export <training checkpoint> --out model.pt [--filter-thresh t]`: extract the D3FlowNet weights of a
// `d3flow train` checkpoint (model + optimizer + schedule) into the plain network checkpoint that `d3flow eval
// --weights`, `d3flow serve --weights` and models/ use, optionally with the motion-filter threshold the weights are
// calibrated for. `--from-network` rewrites an existing network checkpoint instead (same tensors, new threshold).
// d3flow-cli-requires: d3flow_trainer d3flow_net
#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include <cstdio>
#include <filesystem>

#include "cli/commands.h"
#include "common/error.h"
#include "core/net/d3flow_net.h"
#include "core/net/weights.h"
#include "trainer/checkpoint.h"

namespace d3flow {
namespace cli {
namespace {

struct ExportArgs {
  std::string input, out, variant = "full";
  double filter_thresh = 0;
  double keyframe_thresh = -1, motion_damping = -1;  // -1: none given (keep / record none)
  bool from_network = false;
  bool fp16 = false;
};

int RunExport(const ExportArgs& a) {
  if (a.input.empty()) throw InvalidArgument("export: a training checkpoint (ckpt-*.pt or a folder) is required");
  std::string path = a.input;
  if (!a.from_network && std::filesystem::is_directory(path)) {
    path = train::LatestCheckpoint(a.input);
    if (path.empty()) throw IoError(a.input, "no complete checkpoint in this folder");
  }
  if (a.variant != "full" && a.variant != "df" && a.variant != "sf") {
    throw InvalidArgument("export: --variant must be full, df or sf, got '" + a.variant + "'");
  }
  net::D3FlowNetOptions no;
  no.dynamic_branch = a.variant != "sf";  // stored in the network checkpoint; eval/serve then run SF weights as SF
  net::D3FlowNet model(no);
  if (a.from_network) {  // same tensors and dynamic-branch flag (the file's, not --variant), new threshold
    const net::CheckpointMeta old = net::LoadCheckpoint(model, path);
    net::CheckpointMeta meta = old;
    if (a.filter_thresh > 0) meta.filter_thresh = a.filter_thresh;
    if (a.keyframe_thresh >= 0) meta.keyframe_thresh = a.keyframe_thresh;
    if (a.motion_damping >= 0) meta.motion_damping = a.motion_damping;
    meta.fp16 = a.fp16 || old.fp16;  // a float16 file stays float16 (the bundled one is): same tensors
    net::SaveCheckpoint(model, a.out, meta);
    std::printf("export: network checkpoint %s (motion-filter threshold %g, keyframe threshold %g, motion damping %g) "
                "-> %s (%s, thresholds %g / %g, damping %g; -1 = none recorded; %s)\n",
                path.c_str(), old.filter_thresh, old.keyframe_thresh, old.motion_damping, a.out.c_str(),
                model->options().dynamic_branch ? "dual-flow" : "SF", meta.filter_thresh, meta.keyframe_thresh,
                meta.motion_damping, meta.fp16 ? "float16" : "float32");
    return 0;
  }
  const train::TrainState st = train::LoadCheckpoint(path, *model, nullptr, /*restore_rng=*/false);
  net::CheckpointMeta meta;
  meta.filter_thresh = a.filter_thresh;
  meta.keyframe_thresh = a.keyframe_thresh;
  meta.motion_damping = a.motion_damping;
  meta.fp16 = a.fp16;
  net::SaveCheckpoint(model, a.out, meta);
  std::printf("export: %s (step %lld of %lld, %lld samples, %lld non-finite steps skipped) -> %s (%lld parameters)\n",
              path.c_str(), static_cast<long long>(st.step), static_cast<long long>(st.total_steps),
              static_cast<long long>(st.samples_seen), static_cast<long long>(st.nonfinite_steps), a.out.c_str(),
              static_cast<long long>(net::CountParameters(model)));
  return 0;
}

Registrar reg{"export", [](CLI::App& app, CommandFn* fn) {
                auto* a = new ExportArgs();  // lives for the process (CLI11 binds to it)
                auto* sub = app.add_subcommand("export", "Extract D3FlowNet weights from a training checkpoint");
                sub->add_option("checkpoint", a->input, "ckpt-*.pt written by d3flow train, or its folder")->required();
                sub->add_option("--out", a->out, "Network checkpoint to write (for --weights)")->required();
                sub->add_option("--variant", a->variant,
                                "full | df | sf: the --variant the checkpoint was trained with (sf: no dynamic branch)");
                sub->add_option("--filter-thresh", a->filter_thresh,
                                "Motion-filter threshold to store with the weights (eval/serve use it; 0 = none)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--keyframe-thresh", a->keyframe_thresh,
                                "SLAM keyframe-removal threshold to store with the weights (SlamOptions::keyframe_thresh; "
                                "eval/serve use it)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--motion-damping", a->motion_damping,
                                "SLAM new-keyframe motion model to store with the weights (SlamOptions::motion_damping, "
                                "0-1; eval/serve use it)")
                    ->check(CLI::Range(0.0, 1.0));
                sub->add_flag("--fp16", a->fp16,
                              "Store the floating-point tensors as float16 (half the file; loading converts them back "
                              "to float32). With --from-network a float16 input stays float16");
                sub->add_flag("--from-network", a->from_network,
                              "The input is a network checkpoint (models/*.pt), not a training one: rewrite it with "
                              "--filter-thresh / --keyframe-thresh / --motion-damping");
                sub->callback([fn, a] { *fn = [a] { return RunExport(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
