// `d3flow version`: the same as --version, as a subcommand for scripts.
#include <CLI/CLI.hpp>

#include <iostream>

#include "cli/commands.h"

namespace d3flow {
namespace cli {
std::string VersionString();
namespace {
Registrar reg{"version", [](CLI::App& app, CommandFn* fn) {
                auto* sub = app.add_subcommand("version", "Print versions and the GPUs seen");
                sub->callback([fn] {
                  *fn = [] {
                    std::cout << VersionString();
                    return 0;
                  };
                });
              }};
}  // namespace
}  // namespace cli
}  // namespace d3flow
