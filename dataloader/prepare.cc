// prepare pipeline: readers -> resize -> prior -> pair selection -> ShardWriter, a worker per sequence.
#include "dataloader/prepare.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <exception>
#include <mutex>
#include <thread>

#include "common/error.h"
#include "common/progress.h"
#include "dataloader/priors.h"
#include "dataloader/readers.h"
#include "dataloader/shard.h"

namespace d3flow {
namespace data {

void ParseResize(const std::string& s, const std::string& field, int* w, int* h) {
  int a = 0, b = 0;
  char x = 0, extra = 0;
  if (std::sscanf(s.c_str(), "%d%c%d%c", &a, &x, &b, &extra) != 3 || (x != 'x' && x != 'X') || a <= 0 || b <= 0)
    throw InvalidArgument(OptionError("PrepareOptions", field, s, "format WxH with W, H > 0 (e.g. 320x240)"));
  *w = a;
  *h = b;
}

void PrepareOptions::Validate() const {
  const std::string o = "PrepareOptions";
  D3FLOW_CHECK_OPTION(!input.empty(), o, "input", "''");
  D3FLOW_CHECK_OPTION(!output.empty(), o, "output", "''");
  D3FLOW_CHECK_OPTION((width == 0) == (height == 0), o, "width/height", std::to_string(width) + "x" + std::to_string(height));
  D3FLOW_CHECK_OPTION(width >= 0 && width <= 8192 && height >= 0 && height <= 8192, o, "width/height",
                      std::to_string(width) + "x" + std::to_string(height));
  D3FLOW_CHECK_OPTION(jobs >= 0 && jobs <= 256, o, "jobs", std::to_string(jobs));
  D3FLOW_CHECK_OPTION(deflate_level >= 0 && deflate_level <= 9, o, "deflate_level", std::to_string(deflate_level));
  ParseShardImageCodec(image_codec);
  D3FLOW_CHECK_OPTION(jpeg_quality >= 1 && jpeg_quality <= 100, o, "jpeg_quality", std::to_string(jpeg_quality));
  pairs.Validate();
  MakePriorProvider(prior);  // unknown / unavailable kind -> InvalidArgument naming it
}

namespace {

ImageU8 ResizeU8(const ImageU8& in, int w, int h, bool nearest) {
  if (w == 0 || (in.width == w && in.height == h)) return in;
  const int type = in.channels == 3 ? CV_8UC3 : CV_8UC1;
  cv::Mat src(in.height, in.width, type, const_cast<uint8_t*>(in.data.data()));
  ImageU8 out(w, h, in.channels);
  cv::Mat dst(h, w, type, out.data.data());
  cv::resize(src, dst, cv::Size(w, h), 0, 0, nearest ? cv::INTER_NEAREST : cv::INTER_AREA);
  return out;
}

ImageF32 ResizeF32Nearest(const ImageF32& in, int w, int h, float sx, float sy) {
  if (w == 0 || (in.width == w && in.height == h)) return in;
  const int type = CV_32FC(in.channels);
  cv::Mat src(in.height, in.width, type, const_cast<float*>(in.data.data()));
  ImageF32 out(w, h, in.channels);
  cv::Mat dst(h, w, type, out.data.data());
  cv::resize(src, dst, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
  if (in.channels == 2)
    for (size_t i = 0; i < out.size(); i += 2) {
      out.data[i] *= sx;
      out.data[i + 1] *= sy;
    }
  return out;
}

struct SeqJob {
  SequenceDir dir;
  Sequence seq;
};

void ProcessSequence(const PrepareOptions& o, const SeqJob& job, ShardWriter& writer, ProgressBar& bar,
                     const std::atomic<bool>& failed, const std::atomic<bool>* stop, std::atomic<int64_t>& npairs) {
  const Sequence& s = job.seq;
  const int W = o.width ? o.width : s.width, H = o.height ? o.height : s.height;
  const double sx = double(W) / s.width, sy = double(H) / s.height;
  auto prior = MakePriorProvider(o.prior);
  if (prior->needs_object_mask() && !s.has_object_mask())
    throw InvalidArgument("--prior " + o.prior + ": sequence " + s.source_path +
                          " has no object mask (only our generator's data has one); use --prior saliency");
  ShardSequenceMeta m;
  m.name = job.dir.name;
  m.source_path = s.source_path;
  m.num_frames = s.num_frames;
  m.width = W;
  m.height = H;
  m.stereo = s.has_right();
  m.baseline = s.baseline;
  m.prior = o.prior;
  const bool gt = o.write_ground_truth;
  m.gt_poses = gt && s.has_gt_poses();
  m.gt_depth = gt && s.has_depth();
  m.gt_flow = gt && s.has_flow();
  m.gt_dynamic_mask = gt && s.has_dynamic_mask();
  m.gt_object_mask = gt && s.has_object_mask();
  const int handle = writer.BeginSequence(m);
  PairSelector selector(o.pairs);
  ShardPairs pairs;
  std::vector<Intrinsics> Ks;
  for (int i = 0; i < s.num_frames; ++i) {
    if (failed.load()) return;
    if (stop && stop->load()) throw InvalidArgument("prepare stopped");
    const Intrinsics& k0 = s.intrinsics[size_t(i)];
    // Pixel centres map as u' = (u + 0.5) sx - 0.5 (OpenCV resize alignment).
    const Intrinsics K{k0.fx * sx, k0.fy * sy, (k0.cx + 0.5) * sx - 0.5, (k0.cy + 0.5) * sy - 0.5};
    Ks.push_back(K);
    const ImageU8 left = ResizeU8(s.Left(i), W, H, false);
    ImageU8 right;
    if (m.stereo) right = ResizeU8(s.Right(i), W, H, false);
    ImageU8 obj;
    if (s.has_object_mask()) obj = ResizeU8(s.ObjectMask(i), W, H, true);
    PriorInput pin;
    pin.rgb = &left;
    pin.object_mask = obj.empty() ? nullptr : &obj;
    const ImageU8 pm = prior->Compute(pin);
    ImageF32 depth, flow;
    ImageU8 dyn;
    ShardGtFrame g;
    if (m.gt_depth) {
      depth = ResizeF32Nearest(s.Depth(i), W, H, 1, 1);
      g.depth = &depth;
    }
    if (m.gt_flow && i + 1 < s.num_frames) {
      flow = ResizeF32Nearest(s.Flow(i), W, H, float(sx), float(sy));
      g.flow = &flow;
    }
    if (m.gt_dynamic_mask) {
      dyn = ResizeU8(s.DynamicMask(i), W, H, true);
      g.dynamic_mask = &dyn;
    }
    if (m.gt_object_mask) g.object_mask = &obj;
    writer.WriteFrame(handle, i, left, m.stereo ? &right : nullptr, pm, g);
    for (const auto& c : selector.AddFrame(left, K)) {
      pairs.pairs.push_back({c.i, c.j});
      pairs.flow.push_back(c.mean_flow);
      pairs.init_pose.push_back(c.T_j_from_i);
    }
    bar.Increment(m.name);
  }
  npairs += int64_t(pairs.pairs.size());
  writer.EndSequence(handle, Ks, s.timestamps, pairs, m.gt_poses ? s.gt_poses : std::vector<geo::Pose7>{});
}

}  // namespace

PrepareStats RunPrepare(const PrepareOptions& o, const std::atomic<bool>* stop) {
  o.Validate();
  const auto t0 = std::chrono::steady_clock::now();
  // Open (and validate) every sequence before creating the shard: layout errors fail fast.
  std::vector<SeqJob> jobs;
  for (const auto& d : FindSequences(o.kind, o.input)) jobs.push_back({d, ReadSequence(o.kind, d.path, d.name)});
  int64_t total = 0;
  for (const auto& j : jobs) total += j.seq.num_frames;
  ShardWriterOptions wo;
  wo.deflate_level = o.deflate_level;
  wo.image_codec = ParseShardImageCodec(o.image_codec);
  wo.jpeg_quality = o.jpeg_quality;
  wo.gt_half = o.gt_half;
  ShardWriter writer(o.output, DatasetKindName(o.kind) + ":" + o.input, wo);
  ProgressBar bar("prepare", total, o.progress);
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::atomic<int64_t> npairs{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  const int nthreads = std::max(1, std::min<int>(int(jobs.size()), o.jobs > 0 ? o.jobs : int(std::thread::hardware_concurrency())));
  auto worker = [&] {
    for (;;) {
      const size_t k = next++;
      if (k >= jobs.size() || failed.load()) return;
      try {
        ProcessSequence(o, jobs[k], writer, bar, failed, stop, npairs);
      } catch (...) {
        std::lock_guard<std::mutex> l(error_mutex);
        if (!error) error = std::current_exception();
        failed = true;
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int i = 0; i < nthreads; ++i) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (error) {
    writer.Abort();
    std::rethrow_exception(error);
  }
  writer.Commit();
  bar.Finish();
  PrepareStats st;
  st.sequences = int(jobs.size());
  st.frames = total;
  st.pairs = npairs.load();
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  st.frames_per_second = st.seconds > 0 ? double(total) / st.seconds : 0;
  return st;
}

}  // namespace data
}  // namespace d3flow
