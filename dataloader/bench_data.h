// Data-pipeline throughput benchmark: synth render+write, prepare, and shard reads (frames/s).
#pragma once

#include <string>

namespace d3flow {
namespace data {

struct DataBenchOptions {
  int width = 320, height = 240;
  int frames = 40;          // per sequence
  int sequences = 2;
  int dynamic_objects = 2;
  int jobs = 0;             // prepare workers (0 = hardware concurrency)
  int render_threads = 0;   // synth threads (0 = hardware concurrency)
  int decode_threads = 2;   // shard reader workers
  int reads = 400;          // random frame reads
  std::string work_dir;     // scratch folder (created; removed afterwards unless keep)
  bool keep = false;
  void Validate() const;
};

struct DataBenchResult {
  double synth_fps = 0;          // rendered + written frames/s (PointOdyssey layout, stereo)
  double prepare_fps = 0;        // frames/s through prepare (saliency prior, pairs)
  double read_sequential_fps = 0;
  double read_random_fps = 0;
  double read_batch_fps = 0;     // random clips of 7 frames requested together (ReadFrames)
  int64_t shard_bytes = 0;
  int64_t pairs = 0;
};

DataBenchResult RunDataBenchmark(const DataBenchOptions& options);

}  // namespace data
}  // namespace d3flow
