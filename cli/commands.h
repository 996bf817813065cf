// Subcommand registry of the d3flow binary: each cmd_<name>.cc defines one Register<Name>() that adds its
// CLI11 subcommand and sets a callback; main() runs the callback and maps exceptions to exit codes.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace d3flow {
namespace cli {

// The callback of a parsed subcommand returns the process exit code.
using CommandFn = std::function<int()>;

struct CommandRegistration {
  std::string name;
  std::function<void(CLI::App& app, CommandFn* fn)> add;
};

// Static registration: `static d3flow::cli::Registrar r{"synth", [](CLI::App& app, CommandFn* fn){...}};`
std::vector<CommandRegistration>& Registry();
struct Registrar {
  Registrar(std::string name, std::function<void(CLI::App&, CommandFn*)> add);
};

}  // namespace cli
}  // namespace d3flow
