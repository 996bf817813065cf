// `d3flow shard info <file>`: summary of an HDF5 training shard (ground truth is only listed, never opened).
#if defined(D3FLOW_DATALOADER_AVAILABLE)
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>

#include "cli/commands.h"
#include "dataloader/shard.h"

namespace d3flow {
namespace cli {
namespace {

int RunShardInfo(const std::string& path) {
  data::ShardReader r(path);
  int64_t image_bytes = 0;
  for (const auto& s : r.sequences()) image_bytes += s.image_bytes;
  std::printf("shard %s\n  format d3flow-shard version %d\n  source %s\n  sequences %zu, frames %lld\n"
              "  image codec %s, images %.2f MiB (%.1f KiB per frame)\n",
              path.c_str(), r.format_version(), r.source().c_str(), r.sequences().size(),
              (long long)r.total_frames(), r.image_codec().c_str(), double(image_bytes) / (1024.0 * 1024.0),
              r.total_frames() > 0 ? double(image_bytes) / 1024.0 / double(r.total_frames()) : 0.0);
  for (const auto& s : r.sequences()) {
    float lo = 0, hi = 0;
    if (!s.pairs.flow.empty()) {
      lo = *std::min_element(s.pairs.flow.begin(), s.pairs.flow.end());
      hi = *std::max_element(s.pairs.flow.begin(), s.pairs.flow.end());
    }
    std::printf("  %-32s %5d frames %4dx%-4d %s %-4s prior=%-8s pairs=%-6zu flow=[%.1f, %.1f] px gt=%s\n",
                s.name.c_str(), s.num_frames, s.width, s.height, s.has_right ? "stereo" : "mono  ",
                s.image_codec.c_str(), s.prior.c_str(), s.pairs.pairs.size(), lo, hi,
                s.has_ground_truth ? "yes" : "no");
  }
  return 0;
}

Registrar reg{"shard", [](CLI::App& app, CommandFn* fn) {
                auto* sub = app.add_subcommand("shard", "Inspect HDF5 training shards");
                sub->require_subcommand(1);
                auto path = std::make_shared<std::string>();
                auto* info = sub->add_subcommand("info", "Print a summary of a shard");
                info->add_option("file", *path, "Shard file")->required();
                info->callback([fn, path] { *fn = [path] { return RunShardInfo(*path); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
#endif
