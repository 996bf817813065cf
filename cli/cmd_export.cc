// `d3flow export <training checkpoint> --out model.pt [--filter-thresh t]`: extract the D3FlowNet weights of a
// `d3flow train` checkpoint (model + optimizer + schedule) into the plain network checkpoint that `d3flow eval
// --weights`, `d3flow serve --weights` and models/ use, optionally with the motion-filter threshold the weights are
// calibrated for. `--from-network` rewrites an existing network checkpoint instead (same tensors, new threshold), or,
// with `--average B.pt[:W] ...`, writes the weighted mean of it and the other network checkpoints (a model soup).
// d3flow-cli-requires: d3flow_trainer d3flow_net
#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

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
  std::vector<std::string> average;  // FILE[:W]: network checkpoints averaged with the input (--from-network)
  double input_weight = 1;
};

// "model.pt" -> {model.pt, 1}; "model.pt:0.5" -> {model.pt, 0.5} (a suffix that is not a number stays in the path).
std::pair<std::string, double> SplitWeight(const std::string& spec) {
  const auto colon = spec.rfind(':');
  if (colon != std::string::npos && colon + 1 < spec.size()) {
    char* end = nullptr;
    const double w = std::strtod(spec.c_str() + colon + 1, &end);
    if (end != nullptr && *end == '\0') return {spec.substr(0, colon), w};
  }
  return {spec, 1.0};
}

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
  if (!a.average.empty() && !a.from_network)
    throw InvalidArgument("export: --average mixes network checkpoints; add --from-network (the input is one too)");
  if (a.from_network) {  // same tensors and dynamic-branch flag (the file's, not --variant), new threshold
    net::CheckpointMeta old;
    if (a.average.empty()) {
      old = net::LoadCheckpoint(model, path);
    } else {  // a weighted mean of the input and the --average files; the input's meta is kept
      std::vector<std::string> paths{path};
      std::vector<double> weights{a.input_weight};
      for (const auto& spec : a.average) {
        const auto pw = SplitWeight(spec);
        paths.push_back(pw.first);
        weights.push_back(pw.second);
      }
      old = net::AverageCheckpoints(model, paths, weights);
      double total = 0;
      for (double w : weights) total += w;
      for (size_t i = 0; i < paths.size(); ++i)
        std::printf("export: average %s x %.4g\n", paths[i].c_str(), weights[i] / total);
    }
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
                sub->add_option("--average", a->average,
                                "With --from-network: a network checkpoint FILE[:W] averaged into the output (repeat "
                                "for several; W = 1 unless given): every float tensor becomes the weighted mean of the "
                                "input and these files (a \"model soup\" of continuations of one parent)");
                sub->add_option("--input-weight", a->input_weight, "The input's weight in --average (default 1)")
                    ->check(CLI::NonNegativeNumber);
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
