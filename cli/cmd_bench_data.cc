// `d3flow bench-data`: throughput of the data pipeline (synth, prepare, shard reader) in frames/s.
#if defined(D3FLOW_DATALOADER_AVAILABLE) && defined(D3FLOW_DATALOADER_HAS_OPENCV)
#include <CLI/CLI.hpp>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <thread>

#include "cli/commands.h"
#include "dataloader/bench_data.h"

namespace d3flow {
namespace cli {
namespace {

int RunBenchData(data::DataBenchOptions o) {
  if (o.work_dir.empty())
    o.work_dir = (std::filesystem::temp_directory_path() / ("d3flow_bench_data_" + std::to_string(::getpid()))).string();
  const auto r = data::RunDataBenchmark(o);
  std::printf("bench-data: %dx%d, %d sequences x %d frames, %u cores\n", o.width, o.height, o.sequences, o.frames,
              std::thread::hardware_concurrency());
  std::printf("  synth (render + write, stereo, PointOdyssey layout): %8.1f frames/s\n", r.synth_fps);
  std::printf("  prepare (decode, saliency prior, pairs, deflate):     %8.1f frames/s  (%lld pairs, shard %.1f MB)\n",
              r.prepare_fps, (long long)r.pairs, r.shard_bytes / 1e6);
  std::printf("  shard reader, sequential (%d decode threads):         %8.1f frames/s\n", o.decode_threads,
              r.read_sequential_fps);
  std::printf("  shard reader, random single frames:                   %8.1f frames/s\n", r.read_random_fps);
  std::printf("  shard reader, random 7-frame clips:                   %8.1f frames/s\n", r.read_batch_fps);
  return 0;
}

Registrar reg{"bench-data", [](CLI::App& app, CommandFn* fn) {
                auto o = std::make_shared<data::DataBenchOptions>();
                auto* sub = app.add_subcommand("bench-data", "Benchmark synth, prepare and the shard reader (frames/s)");
                sub->add_option("--width", o->width, "Image width");
                sub->add_option("--height", o->height, "Image height");
                sub->add_option("--frames", o->frames, "Frames per sequence");
                sub->add_option("--sequences", o->sequences, "Sequences");
                sub->add_option("--jobs", o->jobs, "prepare workers (0 = all cores)");
                sub->add_option("--decode-threads", o->decode_threads, "Shard reader decode threads");
                sub->add_option("--reads", o->reads, "Random reads");
                sub->add_option("--work-dir", o->work_dir, "Scratch folder (default: a temp folder, removed)");
                sub->add_flag("--keep", o->keep, "Keep the scratch folder");
                sub->callback([fn, o] { *fn = [o] { return RunBenchData(*o); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
#endif
