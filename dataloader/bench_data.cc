// Data-pipeline benchmark: times the generator, prepare and the shard reader on a scratch dataset.
#include "dataloader/bench_data.h"

#include <chrono>
#include <filesystem>
#include <thread>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/prepare.h"
#include "dataloader/shard.h"
#include "dataloader/synth_io.h"

namespace d3flow {
namespace data {

void DataBenchOptions::Validate() const {
  const std::string o = "DataBenchOptions";
  D3FLOW_CHECK_OPTION(width >= 16 && height >= 16, o, "width/height", std::to_string(width) + "x" + std::to_string(height));
  D3FLOW_CHECK_OPTION(frames >= 2, o, "frames", std::to_string(frames));
  D3FLOW_CHECK_OPTION(sequences >= 1, o, "sequences", std::to_string(sequences));
  D3FLOW_CHECK_OPTION(reads >= 1, o, "reads", std::to_string(reads));
  D3FLOW_CHECK_OPTION(!work_dir.empty(), o, "work_dir", "''");
}

DataBenchResult RunDataBenchmark(const DataBenchOptions& o) {
  o.Validate();
  namespace fs = std::filesystem;
  using clk = std::chrono::steady_clock;
  auto secs = [](clk::time_point a) { return std::chrono::duration<double>(clk::now() - a).count(); };
  const int hw = int(std::max(1u, std::thread::hardware_concurrency()));
  DataBenchResult r;
  const std::string root = o.work_dir + "/dataset";
  fs::create_directories(root);
  auto t = clk::now();
  for (int k = 0; k < o.sequences; ++k) {
    SynthOptions so;
    so.width = o.width;
    so.height = o.height;
    so.num_frames = o.frames;
    so.num_dynamic_objects = o.dynamic_objects;
    so.seed = uint64_t(k + 1);
    so.threads = o.render_threads > 0 ? o.render_threads : hw;
    SynthWriteOptions wo;
    wo.layout = DatasetKind::kPointOdyssey;
    WriteSynthDataset(SynthScene(so), root + "/seq" + std::to_string(k), wo);
  }
  r.synth_fps = o.sequences * o.frames / secs(t);
  PrepareOptions po;
  po.kind = DatasetKind::kPointOdyssey;
  po.input = root;
  po.output = o.work_dir + "/bench.h5";
  po.prior = "saliency";
  po.jobs = o.jobs;
  po.progress = false;
  po.pairs.window = 6;
  po.pairs.flow_lo = 2;
  po.pairs.flow_hi = 80;
  const PrepareStats st = RunPrepare(po);
  r.prepare_fps = st.frames_per_second;
  r.pairs = st.pairs;
  r.shard_bytes = int64_t(fs::file_size(po.output));
  ShardReaderOptions ro;
  ro.decode_threads = o.decode_threads;
  ShardReader reader(po.output, ro);
  const int S = int(reader.sequences().size());
  t = clk::now();
  int64_t n = 0;
  for (int s = 0; s < S; ++s) {
    std::vector<int> all;
    for (int i = 0; i < reader.sequences()[size_t(s)].num_frames; ++i) all.push_back(i);
    n += int64_t(reader.ReadFrames(s, all).size());
  }
  r.read_sequential_fps = double(n) / secs(t);
  uint64_t state = 12345;
  auto rnd = [&](int m) {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return int((state >> 33) % uint64_t(m));
  };
  t = clk::now();
  for (int k = 0; k < o.reads; ++k) {
    const int s = rnd(S);
    reader.ReadFrame(s, rnd(reader.sequences()[size_t(s)].num_frames));
  }
  r.read_random_fps = o.reads / secs(t);
  t = clk::now();
  int64_t nb = 0;
  for (int k = 0; k < std::max(1, o.reads / 7); ++k) {
    const int s = rnd(S);
    const int N = reader.sequences()[size_t(s)].num_frames;
    const int start = rnd(std::max(1, N - 7));
    std::vector<int> clip;
    for (int i = start; i < std::min(N, start + 7); ++i) clip.push_back(i);
    nb += int64_t(reader.ReadFrames(s, clip).size());
  }
  r.read_batch_fps = double(nb) / secs(t);
  if (!o.keep) RemoveAll(o.work_dir);
  return r;
}

}  // namespace data
}  // namespace d3flow
