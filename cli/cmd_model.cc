// `d3flow model info`: D3FlowNet's parameter count by part (DROID's ~4.0 M plus the D3Flow heads), optionally
// after loading our checkpoint or a DROID state dict.
// d3flow-cli-requires: d3flow_net
#include <CLI/CLI.hpp>

#include <cstdio>
#include <memory>
#include <string>

#include "cli/commands.h"
#include "core/net/d3flow_net.h"
#include "core/net/weights.h"

namespace d3flow {
namespace cli {
namespace {

struct ModelInfoArgs {
  std::string checkpoint, droid;
};

int RunModelInfo(const ModelInfoArgs& a) {
  net::D3FlowNet model;
  if (!a.checkpoint.empty()) net::LoadCheckpoint(model, a.checkpoint);
  if (!a.droid.empty()) {
    auto r = net::LoadDroidStateDict(model, a.droid);
    std::printf("DROID weights %s: %zu tensors loaded, %zu unused, %zu left at init\n", a.droid.c_str(),
                r.loaded.size(), r.unused.size(), r.not_in_file.size());
  }
  auto count = [&](const char* p) { return static_cast<long long>(net::CountParameters(model, p)); };
  const long long fnet = count("fnet."), cnet = count("cnet."), dyn_enc = count("update.dyn_encoder."),
                  dyn_flow = count("update.dyn_flow."), mask = count("update.mask."), total = count("");
  const long long update_droid = count("update.") - dyn_enc - dyn_flow - mask;
  std::printf("D3FlowNet parameters\n");
  std::printf("  fnet   (feature encoder, 128 ch, instance norm)        %9lld\n", fnet);
  std::printf("  cnet   (context encoder, 256 ch = net 128 + inp 128)    %9lld\n", cnet);
  std::printf("  update (DROID: corr/flow encoders, ConvGRU, r_s and w heads, GraphAgg) %9lld\n", update_droid);
  std::printf("  = DROID-SLAM's network                                  %9lld (~4.0 M)\n", fnet + cnet + update_droid);
  std::printf("  update.dyn_encoder (F_s, M_d -> 64 motion features)     %9lld\n", dyn_enc);
  std::printf("  update.dyn_flow    (dynamic flow F_d head)              %9lld\n", dyn_flow);
  std::printf("  update.mask        (mask increment dM_d head)           %9lld\n", mask);
  std::printf("  total                                                   %9lld\n", total);
  return 0;
}

Registrar reg{"model", [](CLI::App& app, CommandFn* fn) {
                auto* sub = app.add_subcommand("model", "Inspect the D3Flow network");
                sub->require_subcommand(1);
                auto args = std::make_shared<ModelInfoArgs>();
                auto* info = sub->add_subcommand("info", "Parameter count by part (DROID + D3Flow heads)");
                info->add_option("--checkpoint", args->checkpoint, "Load a d3flow checkpoint first");
                info->add_option("--droid", args->droid, "Load a DROID-SLAM state dict (droid.pth) first");
                info->callback([fn, args] { *fn = [args] { return RunModelInfo(*args); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
