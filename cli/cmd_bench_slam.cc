// `d3flow bench-slam`: SLAM throughput (frames/s) and peak memory at given resolutions on procedurally generated
// synthetic frames (rendered on the fly, not timed), with the memory sampled along the run to show it stays
// bounded (frame buffer of --max-keyframes slots; the oldest keyframes are evicted). --profile adds, per size, a
// synchronised run with the milliseconds per frame of every SLAM stage (core/slam/profile.h).
// d3flow-cli-requires: d3flow_evaluator_slam
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>
#include <thread>

#include <torch/torch.h>

#include "cli/commands.h"
#include "cli/slam_flags.h"
#include "common/error.h"
#include "core/net/weights.h"
#include "core/ops/correlation.h"
#include "core/ops/device_memory.h"
#include "core/slam/net_operator.h"
#include "core/slam/profile.h"
#include "core/slam/slam.h"
#include "dataloader/synth.h"
#include "evaluator/dataset_source.h"
#include "evaluator/oracle_source.h"
#include "evaluator/slam_runner.h"

namespace d3flow {
namespace cli {
namespace {

struct BenchArgs {
  std::string sizes = "240x320,240x808";
  int64_t frames = 2000;
  std::string device = "cpu";
  bool oracle = false;
  std::string weights;
  int64_t max_keyframes = 64;
  int64_t filler_batch = 16;     // SlamOptions::filler_batch
  int64_t filler_cache_mb = 2048; // SlamOptions::filler_cache_mb (0: the filler re-renders and re-encodes)
  int64_t edge_chunk = 0;         // SlamOptions::operator_edge_chunk
  int64_t edge_pixels = 0;        // SlamOptions::operator_edge_pixels
  SlamSpeedFlags speed;           // --amp, --fused-projection, ... --frontend-corr (cli/slam_flags.h)
  // -1 (the default): 0 with --weights (the SLAM's own keyframes with the weights' recorded settings, as `d3flow eval`
  // runs them: issue 18's setting), 4 without (random weights: their near-zero flow would never pass the filter).
  int64_t keyframe_every = -1;
  int64_t samples = 4;
  bool profile = false;          // a second, synchronised run per size with the stage breakdown
  int64_t profile_frames = 300;  // frames of that run (at most --frames)
  // With --keyframe-every 0 the SLAM's own keyframe decisions run: each of these < 0 means the value recorded with
  // the weights (`d3flow export --filter-thresh / --keyframe-thresh / --motion-damping`, as `d3flow eval` applies
  // them), else SlamOptions' default (filter 2.4, DROID's keyframe removal 4.0, no motion model).
  double filter_thresh = -1;     // motion filter (mean flow, px at 1/8)
  int64_t filter_iters = 1;      // SlamOptions::filter_iters
  double keyframe_thresh = -1;   // SlamOptions::keyframe_thresh
  double motion_damping = -1;    // SlamOptions::motion_damping
};


// The stage breakdown of a profiled run (core/slam/profile.h): inclusive ms per frame of every stage, its calls,
// and its share of the run's wall time. Stages nest ("track/frontend/update/operator/net").
void PrintProfile(int h, int w, int64_t frames, int64_t keyframes, double wall_s,
                  const std::vector<slam::profile::StageTime>& stages) {
  std::printf("\nprofile %dx%d: %lld frames, %lld keyframes, %.2f fps with a device synchronisation at every stage "
              "boundary (inclusive times; children indented)\n",
              h, w, (long long)frames, (long long)keyframes, frames / wall_s);
  std::printf("| stage | calls | ms / frame | ms / call | share of wall | ops / call | host syncs / call | peak CUDA MB |\n"
              "|---|---|---|---|---|---|---|---|\n");
  std::vector<slam::profile::StageTime> sorted = stages;
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const auto& x, const auto& y) { return x.stage < y.stage; });  // parents before children
  for (const auto& st : sorted) {
    const size_t depth = size_t(std::count(st.stage.begin(), st.stage.end(), '/'));
    const std::string leaf = st.stage.substr(st.stage.rfind('/') == std::string::npos ? 0 : st.stage.rfind('/') + 1);
    const double calls = double(std::max<int64_t>(1, st.calls));
    std::printf("| %s%s | %lld | %.2f | %.3f | %.1f %% | %.0f | %.1f | %.1f |\n", std::string(depth * 4, ' ').c_str(),
                leaf.c_str(), (long long)st.calls, 1e3 * st.seconds / double(frames), 1e3 * st.seconds / calls,
                100.0 * st.seconds / wall_s, double(st.ops) / calls, double(st.host_syncs) / calls,
                double(st.peak_bytes) / 1048576.0);
  }
  // Where the host syncs of the table come from (the op chain: outermost op > direct parent > the sync).
  const auto sources = slam::profile::SyncSources();
  if (sources.empty()) {
    std::printf("\nhost syncs %dx%d: none counted\n", h, w);
    return;
  }
  std::printf("\nhost syncs %dx%d by op chain (under the innermost stage; outermost op > direct parent > sync)\n"
              "| stage | op chain | syncs | per frame |\n|---|---|---|---|\n", h, w);
  for (const auto& src : sources)
    std::printf("| %s | %s | %lld | %.2f |\n", src.stage.c_str(), src.ops.c_str(), (long long)src.count,
                double(src.count) / double(frames));
}

// Makes every k-th frame a keyframe candidate (a random-weight or untrained network has no meaningful motion
// filter; benchmarks should not depend on it). Everything else is forwarded.
class EveryK : public slam::UpdateOperator {
 public:
  EveryK(std::shared_ptr<slam::UpdateOperator> op, int64_t k) : op_(std::move(op)), k_(k) {}
  std::string name() const override { return op_->name(); }
  slam::EncodedFrame Encode(const slam::FrameInput& f) override { return op_->Encode(f); }
  void Store(const slam::EncodedFrame& e, slam::FrameBuffer& b, int64_t s) override { op_->Store(e, b, s); }
  slam::EncodedFrame ForFiller(const slam::EncodedFrame& e) const override { return op_->ForFiller(e); }
  double MotionMagnitude(const slam::FrameBuffer& b, int64_t ref, const slam::EncodedFrame& e) override {
    (void)op_->MotionMagnitude(b, ref, e);  // keep its cost in the measurement
    return (e.index % k_ == 0) ? 1e9 : 0.0;
  }
  slam::EdgeState InitEdges(const slam::FrameBuffer& b, const at::Tensor& ii, const at::Tensor& jj,
                            slam::EdgeCorr corr) override {
    return op_->InitEdges(b, ii, jj, corr);
  }
  slam::UpdateResult Update(const slam::FrameBuffer& b, const at::Tensor& ii, const at::Tensor& jj,
                            const at::Tensor& c, const at::Tensor& t, slam::EdgeState& s) override {
    return op_->Update(b, ii, jj, c, t, s);
  }

 private:
  std::shared_ptr<slam::UpdateOperator> op_;
  int64_t k_;
};

void Sync(const std::string& device) {
  if (device.rfind("cuda", 0) == 0) {
    // A tiny host copy forces the stream to finish before timing.
    (void)at::zeros({1}, torch::Device(device)).cpu();
  }
}

int RunBench(const BenchArgs& a) {
  if (a.frames < 2) throw InvalidArgument(OptionError("bench-slam", "--frames", std::to_string(a.frames), ">= 2"));
  if (a.keyframe_every < -1)
    throw InvalidArgument(OptionError("bench-slam", "--keyframe-every", std::to_string(a.keyframe_every),
                                      ">= 0, or -1 (auto: 0 with --weights, else 4)"));
  const int64_t every = a.keyframe_every >= 0 ? a.keyframe_every : (a.weights.empty() ? 4 : 0);
  const char* every_note = a.keyframe_every >= 0 ? "" : (a.weights.empty() ? " (auto: forced, random weights)"
                                                                            : " (auto: the weights' motion filter)");
  const bool cuda = a.device.rfind("cuda", 0) == 0;
  a.speed.CheckDevice("bench-slam", a.device);
  const int dev_index = cuda && a.device.size() > 5 ? std::stoi(a.device.substr(5)) : 0;
  const c10::Device dev = cuda ? c10::Device(c10::kCUDA, c10::DeviceIndex(dev_index)) : c10::Device(c10::kCPU);
  std::printf("bench-slam: %lld frames, device %s, %s, amp %s, fused projection %s, cuda graphs %s, encoder graphs %s, "
              "ba graphs %s, cudnn benchmark %s, cudnn tf32 %s, corr half %s, frontend corr %s, dba fused %s, "
              "net dtype %s, channels last %s, "
              "max_keyframes %lld, keyframe every %lld frames%s, torch %s\n",
              (long long)a.frames, a.device.c_str(), a.oracle ? "oracle" : "d3flow-net", a.speed.amp.c_str(),
              a.speed.fused_projection.c_str(), a.speed.cuda_graphs.c_str(), a.speed.encoder_graphs.c_str(),
              a.speed.ba_graphs.c_str(),
              a.speed.cudnn_benchmark.c_str(), at::globalContext().allowTF32CuDNN() ? "on" : "off",
              a.speed.corr_half.c_str(), a.speed.frontend_corr.c_str(), a.speed.dba_fused.c_str(), a.speed.net_dtype.c_str(),
              a.speed.channels_last.c_str(), (long long)a.max_keyframes, (long long)every,
              every_note, TORCH_VERSION);
  std::stringstream ss(a.sizes);
  std::string sz;
  std::printf("| size (HxW) | frames | keyframes | evicted | fps | track fps | backend s | filler s | buffer MB | "
              "peak %s MB | rss MB along the run |\n",
              cuda ? "CUDA" : "RSS");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|\n");
  while (std::getline(ss, sz, ',')) {
    int h = 0, w = 0;
    if (std::sscanf(sz.c_str(), "%dx%d", &h, &w) != 2 || h % 8 || w % 8 || h < 16 || w < 16)
      throw InvalidArgument(OptionError("bench-slam", "--sizes", sz, "HxW, multiples of 8, >= 16"));
    data::SynthOptions so;
    so.width = w;
    so.height = h;
    so.num_frames = int(a.frames);
    so.num_dynamic_objects = 2;
    so.stereo = false;
    so.threads = int(std::max(1u, std::thread::hardware_concurrency()));
    data::Sequence seq = eval::SynthSequence(so, "bench", 32);
    eval::SlamRunOptions ro;
    ro.oracle = a.oracle;
    ro.weights = a.weights;
    ro.slam.device = a.device;
    ro.slam.max_keyframes = a.max_keyframes;
    ro.slam.filler_batch = a.filler_batch;
    ro.slam.filler_cache_mb = a.filler_cache_mb;
    ro.slam.filter_iters = a.filter_iters;
    ro.slam.operator_edge_chunk = a.edge_chunk;
    ro.slam.operator_edge_pixels = a.edge_pixels;
    a.speed.ApplyTo(&ro.slam);
    // Forced keyframes are kept (no removal of near-duplicates, which an untrained network's near-zero flow would
    // trigger every time), so the buffer fills and the oldest keyframes are evicted: the bounded-memory path runs.
    if (every > 0) ro.slam.keyframe_thresh = 0;
    // One run over n frames: the table row (profiled = false) or the stage breakdown (profiled = true).
    auto run = [&](int64_t n, bool profiled) {
      net::CheckpointMeta meta;
      auto op = eval::MakeOperator(seq, ro, h, w, &meta);
      const auto net_op = std::dynamic_pointer_cast<slam::NetUpdateOperator>(op);  // null for the oracle
      slam::SlamOptions so = ro.slam;
      if (every > 0) {
        op = std::make_shared<EveryK>(op, every);
      } else {
        eval::SlamRunOptions ko = ro;  // the flags given, else the weights' recorded settings, else the defaults
        if (a.filter_thresh >= 0) ko.slam.filter_thresh = a.filter_thresh;
        if (a.keyframe_thresh >= 0) ko.slam.keyframe_thresh = a.keyframe_thresh;
        if (a.motion_damping >= 0) ko.slam.motion_damping = a.motion_damping;
        ko.weights_filter_thresh = a.filter_thresh < 0;
        ko.weights_keyframe_thresh = a.keyframe_thresh < 0;
        ko.weights_motion_damping = a.motion_damping < 0;
        const std::string d = eval::ApplyRecordedSettings(meta, &ko);
        so = ko.slam;
        if (!profiled) std::fprintf(stderr, "bench-slam %dx%d: motion filter and keyframes: %s\n", h, w, d.c_str());
      }
      if (cuda) ops::ResetCudaPeak(dev_index);
      if (profiled) {
        slam::profile::Reset();
        slam::profile::Enable(cuda, cuda ? int(dev_index) : -1);
      }
      slam::Slam s(so, op);
      double slam_s = 0;
      std::string rss;
      for (int64_t i = 0; i < n; ++i) {
        auto f = eval::LoadFrame(seq, i, h, w, slam::Mode::kMono);
        const auto t0 = std::chrono::steady_clock::now();
        s.Track(f);
        Sync(a.device);
        slam_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        if (!profiled && (i + 1) % std::max<int64_t>(1, n / a.samples) == 0) {
          char b[64];
          const double rss_mb = ops::CurrentMemoryBytes(c10::Device(c10::kCPU)) / 1048576.0;
          std::snprintf(b, sizeof(b), "%s%.0f", rss.empty() ? "" : " / ", rss_mb);
          rss += b;
          // A line per sample on stderr, so a run cut short by a time limit still shows memory along the way.
          std::fprintf(stderr, "bench-slam %dx%d: frame %lld/%lld, %.2f fps so far, %lld keyframes (buffer + archive), "
                               "rss %.0f MB, peak %s %.1f MB\n", h, w, (long long)(i + 1), (long long)n,
                       (i + 1) / slam_s, (long long)s.num_keyframes(), rss_mb, cuda ? "CUDA" : "RSS",
                       double(ops::PeakMemoryBytes(dev)) / 1048576.0);
        }
      }
      const double track_s = slam_s;
      const auto t0 = std::chrono::steady_clock::now();
      auto r = s.Finish([&](int64_t i) { return eval::LoadFrame(seq, i, h, w, slam::Mode::kMono); });
      Sync(a.device);
      slam_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (profiled) {
        slam::profile::Disable();
        PrintProfile(h, w, n, r.stats.keyframes, slam_s, slam::profile::Snapshot());
        return;
      }
      const double peak = double(ops::PeakMemoryBytes(dev));
      std::printf("| %dx%d | %lld | %lld | %lld | %.2f | %.2f | %.1f | %.1f | %.1f | %.1f | %s |\n", h, w,
                  (long long)n, (long long)r.stats.keyframes, (long long)r.stats.evicted, n / slam_s,
                  n / track_s, r.stats.seconds_backend, r.stats.seconds_filler, r.stats.buffer_bytes / 1048576.0,
                  peak / 1048576.0, rss.c_str());
      std::fprintf(stderr, "bench-slam %dx%d: frontend corr %s, net dtype %s, encoder graphs %s, alt corr kernel %s\n",
                   h, w, ro.slam.ResolvedFrontendCorr(h / 8, w / 8).c_str(),
                   ro.slam.ResolvedNetDtype().c_str(), ro.slam.ResolvedEncoderGraphs() ? "on" : "off",
                   ops::GetAltCorrLevelsKernel().c_str());
      if (const std::string corr = ro.slam.ResolvedFrontendCorr(h / 8, w / 8); corr != "alt") {
        // SlamOptions::frontend_corr = volume | hybrid: the frontend's per-edge state (GRU state + the stored volume
        // levels) at its largest.
        std::fprintf(stderr, "bench-slam %dx%d: frontend edge state peak %.1f MB (%s)\n", h, w,
                     r.stats.frontend_state_peak_bytes / 1048576.0,
                     corr == "volume" ? "volumes" : "volume levels 1..3");
      }
      if (ro.slam.ba_graphs) {
        // The frontend's DBA step graphs (SlamOptions::ba_graphs): how many BA calls a graph answered.
        std::fprintf(stderr, "bench-slam %dx%d: ba graphs %lld captured, %lld replays, %lld eager, %lld failed\n", h, w,
                     (long long)r.stats.ba_graphs, (long long)r.stats.ba_graph_replays,
                     (long long)r.stats.ba_graph_eager, (long long)r.stats.ba_graph_failures);
      }
      if (ro.slam.cuda_graphs && net_op) {
        // The update network's graphs (SlamOptions::cuda_graphs; net::UpdateGraphOptions::edge_bucket): how many
        // update passes a graph answered, their mean edge count and the padding the buckets added.
        const net::UpdateGraphStats g = net_op->graph_stats();
        std::fprintf(stderr,
                     "bench-slam %dx%d: update graphs %lld captured, %lld replays, %lld eager, %.1f edges per replay, "
                     "%.1f %% padding edges\n",
                     h, w, (long long)g.graphs, (long long)g.replays, (long long)g.eager,
                     g.replays ? double(g.edges) / double(g.replays) : 0.0,
                     g.edges ? 100.0 * double(g.padded) / double(g.edges + g.padded) : 0.0);
      }
      if (ro.slam.ResolvedEncoderGraphs() && net_op) {
        // The encoder and motion-filter graphs (SlamOptions::encoder_graphs): how many frames a graph answered.
        for (const auto& [what, g] : {std::make_pair("encoder", net_op->encoder_graph_stats()),
                                      std::make_pair("motion filter", net_op->motion_graph_stats())})
          std::fprintf(stderr, "bench-slam %dx%d: %s graphs %lld captured, %lld replays, %lld eager, %lld failed\n", h,
                       w, what, (long long)g.graphs, (long long)g.replays, (long long)g.eager, (long long)g.failures);
      }
    };
    run(a.frames, false);
    std::fflush(stdout);
    if (a.profile) run(std::min(a.frames, a.profile_frames), true);
    std::fflush(stdout);
  }
  return 0;
}

Registrar reg{"bench-slam", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<BenchArgs>();
                auto* sub = app.add_subcommand("bench-slam", "Benchmark the SLAM: fps and peak memory per resolution");
                sub->add_option("--sizes", a->sizes, "Comma-separated HxW list")->capture_default_str();
                sub->add_option("--frames", a->frames, "Frames per size (generated on the fly)")->capture_default_str();
                sub->add_option("--device", a->device, "cpu | cuda | cuda:N")->capture_default_str();
                sub->add_flag("--oracle", a->oracle, "Ground-truth operator instead of the network");
                sub->add_option("--weights", a->weights, "D3FlowNet checkpoint (default: random weights)");
                sub->add_option("--max-keyframes", a->max_keyframes, "Frame-buffer slots")->capture_default_str();
                sub->add_option("--filler-batch", a->filler_batch, "Non-keyframes the trajectory filler refines together")
                    ->capture_default_str()
                    ->check(CLI::PositiveNumber);
                sub->add_option("--filler-cache-mb", a->filler_cache_mb,
                                "Host MiB of feature maps the filler reuses (0 = re-render and re-encode every "
                                "non-keyframe, the behaviour before)")
                    ->capture_default_str()
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--edge-chunk", a->edge_chunk,
                                "The update network over at most this many edges at a time (0 = all at once; the "
                                "same poses, a lower peak memory)")
                    ->capture_default_str()
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--edge-pixels", a->edge_pixels,
                                "The same by size: at most this many edges x (H/8) x (W/8) at a time (e.g. 76800: "
                                "whole at 240x320, 25 edges at 240x808; 0 = off)")
                    ->capture_default_str()
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--amp", a->speed.amp,
                                "Inference precision of the network: off (fp32) | fp16 (CUDA only) | bf16 (CUDA; CPU "
                                "for tests, slow); the geometry stays fp32 (SlamOptions::amp, docs/model.md)")
                    ->capture_default_str()
                    ->check(CLI::IsMember({"off", "fp16", "bf16"}));
                AddSlamSpeedFlags(
                    sub, &a->speed,
                    {/*fused_projection=*/"Induced coordinates and frame distances on CUDA through the fused kernel "
                                          "(on, the default) or geo::ProjectiveTransform's ATen ops (off); CPU: "
                                          "always ATen (SlamOptions::fused_projection)",
                     /*cuda_graphs=*/"The update network's per-edge pass through CUDA graphs captured per input "
                                     "shape and edge-count bucket of 16 (on) or eagerly (off, default: the A/B "
                                     "baseline); eager anyway under --amp and beyond 128 edges or 32 shapes; CUDA "
                                     "only (SlamOptions::cuda_graphs; stderr: captured / replays / eager / padding)",
                     /*ba_graphs=*/"The frontend's DBA steps (all steps of one bundle adjustment) through CUDA "
                                   "graphs captured per shape (on) or eagerly (off, default: the A/B baseline); "
                                   "eager anyway beyond 256 edges or 64 shapes and after a capture failure; CUDA "
                                   "only (SlamOptions::ba_graphs; stderr: captured / replays / eager)"});
                sub->add_option("--samples", a->samples, "Memory samples along the run (table and stderr lines)")
                    ->capture_default_str()
                    ->check(CLI::Range(int64_t{1}, int64_t{1000}));
                sub->add_option("--keyframe-every", a->keyframe_every,
                                "Force a keyframe every N frames, kept (0 = the operator's motion filter with the "
                                "weights' recorded settings; -1, the default: 0 with --weights, else 4)")
                    ->capture_default_str();
                sub->add_option("--filter-thresh", a->filter_thresh,
                                "Motion filter threshold (mean flow, px at 1/8) used with --keyframe-every 0 "
                                "(default: the weights' recorded one, else 2.4)");
                sub->add_option("--filter-iters", a->filter_iters,
                                "Update iterations of the motion filter's flow estimate (1 = DROID's one update)")
                    ->check(CLI::PositiveNumber)
                    ->capture_default_str();
                sub->add_option("--keyframe-thresh", a->keyframe_thresh,
                                "Keyframe-removal threshold used with --keyframe-every 0 (default: the weights' "
                                "recorded one, else 4.0)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--motion-damping", a->motion_damping,
                                "New-keyframe motion model in [0, 1] used with --keyframe-every 0 (default: the "
                                "weights' recorded one, else 0)")
                    ->check(CLI::Range(0.0, 1.0));
                sub->add_flag("--profile", a->profile,
                              "After each size's row, a second run with a device synchronisation at every stage "
                              "boundary and the ms per frame of every stage");
                sub->add_option("--profile-frames", a->profile_frames, "Frames of the profiled run (<= --frames)")
                    ->capture_default_str()
                    ->check(CLI::PositiveNumber);
                sub->callback([fn, a] { *fn = [a] { return RunBench(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
