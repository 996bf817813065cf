// d3flow: one binary, subcommands (synth | prepare | train | eval | serve | submit | ...), like git or colmap.
#include <CLI/CLI.hpp>
#include <torch/torch.h>

#include <cstdio>
#include <iostream>

#include "cli/commands.h"
#include "common/error.h"
#include "d3flow/version.h"

namespace d3flow {
namespace cli {

std::vector<CommandRegistration>& Registry() {
  static std::vector<CommandRegistration> registry;
  return registry;
}

Registrar::Registrar(std::string name, std::function<void(CLI::App&, CommandFn*)> add) {
  Registry().push_back({std::move(name), std::move(add)});
}

std::string VersionString() {
  std::string s = std::string("d3flow ") + D3FLOW_VERSION + "\n";
  s += std::string("libtorch ") + TORCH_VERSION + "\n";
  bool cuda = torch::cuda::is_available();
  s += std::string("cuda ") + (cuda ? "available" : "not available") + ", gpus " +
       std::to_string(cuda ? torch::cuda::device_count() : 0) + "\n";
  return s;
}

}  // namespace cli
}  // namespace d3flow

int main(int argc, char** argv) {
  using namespace d3flow;
  CLI::App app{"d3flow: self-supervised dense SLAM for dynamic scenes (D3FlowSLAM) -- train, evaluate, serve"};
  app.require_subcommand(0, 1);
  bool version = false;
  app.add_flag("--version", version, "Print the d3flow and LibTorch versions and the GPUs seen");
  cli::CommandFn fn;
  for (auto& reg : cli::Registry()) reg.add(app, &fn);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (version) {
    std::cout << cli::VersionString();
    return 0;
  }
  if (!fn) {
    std::cout << app.help();
    return 0;
  }
  try {
    return fn();
  } catch (const InvalidArgument& e) {
    std::fprintf(stderr, "d3flow: error: %s\n", e.what());
    return 2;
  } catch (const IoError& e) {
    std::fprintf(stderr, "d3flow: error: %s\n", e.what());
    return 3;
  } catch (const c10::Error& e) {
    std::fprintf(stderr, "d3flow: internal error: %s\n", e.what_without_backtrace());
    return 4;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "d3flow: error: %s\n", e.what());
    return 1;
  }
}
