// `d3flow export <training checkpoint> --out model.pt`: extract the D3FlowNet weights of a `d3flow train`
// checkpoint (model + optimizer + schedule) into the plain network checkpoint that `d3flow eval --weights`,
// `d3flow serve --weights` and models/ use.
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
};

int RunExport(const ExportArgs& a) {
  if (a.input.empty()) throw InvalidArgument("export: a training checkpoint (ckpt-*.pt or a folder) is required");
  std::string path = a.input;
  if (std::filesystem::is_directory(path)) {
    path = train::LatestCheckpoint(a.input);
    if (path.empty()) throw IoError(a.input, "no complete checkpoint in this folder");
  }
  if (a.variant != "full" && a.variant != "df" && a.variant != "sf") {
    throw InvalidArgument("export: --variant must be full, df or sf, got '" + a.variant + "'");
  }
  net::D3FlowNetOptions no;
  no.dynamic_branch = a.variant != "sf";  // stored in the network checkpoint; eval/serve then run SF weights as SF
  net::D3FlowNet model(no);
  const train::TrainState st = train::LoadCheckpoint(path, *model, nullptr, /*restore_rng=*/false);
  net::SaveCheckpoint(model, a.out);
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
                sub->callback([fn, a] { *fn = [a] { return RunExport(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
