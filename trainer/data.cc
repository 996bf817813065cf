// Clip sampling from shard pair lists, the weighted epoch sampler, augmentation, batching and prefetching.
#include "trainer/data.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "common/error.h"
#include "common/log.h"
#include "dataloader/shard.h"

namespace d3flow {
namespace train {

namespace F = torch::nn::functional;

uint64_t HashMix(uint64_t a, uint64_t b) {
  uint64_t z = a * 0x9E3779B97F4A7C15ull + b + 0x632BE59BD9B4E019ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

uint64_t Rng::Next() {
  state_ += 0x9E3779B97F4A7C15ull;
  return HashMix(state_, 0);
}
double Rng::Uniform() { return double(Next() >> 11) * (1.0 / 9007199254740992.0); }
double Rng::Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
int64_t Rng::Int(int64_t n) { return n <= 1 ? 0 : int64_t(Next() % uint64_t(n)); }

ShardSpec ShardSpec::Parse(const std::string& s) {
  ShardSpec spec;
  const size_t colon = s.rfind(':');
  spec.path = s;
  if (colon != std::string::npos && colon + 1 < s.size() && s.find('/', colon) == std::string::npos) {
    try {
      size_t pos = 0;
      const double w = std::stod(s.substr(colon + 1), &pos);
      if (pos == s.size() - colon - 1) {
        spec.path = s.substr(0, colon);
        spec.weight = w;
      }
    } catch (const std::exception&) {
    }
  }
  if (spec.path.empty()) throw InvalidArgument("--shard '" + s + "': empty path");
  if (!(spec.weight > 0)) throw InvalidArgument("--shard '" + s + "': the weight must be > 0");
  return spec;
}

void AugmentOptions::Validate() const {
  const char* o = "AugmentOptions";
  D3FLOW_CHECK_OPTION(brightness >= 0 && brightness < 1, o, "brightness", std::to_string(brightness));
  D3FLOW_CHECK_OPTION(contrast >= 0 && contrast < 1, o, "contrast", std::to_string(contrast));
  D3FLOW_CHECK_OPTION(saturation >= 0 && saturation < 1, o, "saturation", std::to_string(saturation));
  D3FLOW_CHECK_OPTION(grey_probability >= 0 && grey_probability <= 1, o, "grey_probability",
                      std::to_string(grey_probability));
  D3FLOW_CHECK_OPTION(max_scale > 0, o, "max_scale", std::to_string(max_scale));
  D3FLOW_CHECK_OPTION(min_scale > 0 && min_scale <= max_scale, o, "min_scale", std::to_string(min_scale));
}

void ClipOptions::Validate() const {
  const char* o = "ClipOptions";
  D3FLOW_CHECK_OPTION(frames >= 2, o, "frames", std::to_string(frames));
  D3FLOW_CHECK_OPTION(width >= 0 && width % 8 == 0, o, "width", std::to_string(width));
  D3FLOW_CHECK_OPTION(height >= 0 && height % 8 == 0, o, "height", std::to_string(height));
  D3FLOW_CHECK_OPTION(edge_radius >= 1, o, "edge_radius", std::to_string(edge_radius));
  D3FLOW_CHECK_OPTION(epoch_size >= 0, o, "epoch_size", std::to_string(epoch_size));
  augment.Validate();
}

std::pair<at::Tensor, at::Tensor> ClipEdges(int frames, int radius) {
  std::vector<int64_t> ii, jj;
  for (int i = 0; i < frames; ++i)
    for (int j = 0; j < frames; ++j)
      if (i != j && std::abs(i - j) <= radius) ii.push_back(i), jj.push_back(j);
  return {torch::tensor(ii, torch::kInt64), torch::tensor(jj, torch::kInt64)};
}

ClipLoader::ClipLoader(const std::vector<ShardSpec>& shards, const ClipOptions& options, uint64_t seed,
                       bool read_ground_truth)
    : options_(options), seed_(seed), read_gt_(read_ground_truth), specs_(shards) {
  options_.Validate();
  if (shards.empty()) throw InvalidArgument("training needs at least one --shard");
  int64_t total = 0;
  for (size_t s = 0; s < shards.size(); ++s) {
    auto reader = std::make_shared<data::ShardReader>(shards[s].path);
    std::vector<Start> starts;
    for (size_t q = 0; q < reader->sequences().size(); ++q) {
      const data::ShardSequenceInfo& info = reader->sequences()[q];
      if (width_ == 0) {
        width_ = options_.width ? options_.width : info.width / 8 * 8;
        height_ = options_.height ? options_.height : info.height / 8 * 8;
      }
      if (info.width < width_ || info.height < height_) {
        throw InvalidArgument("shard " + shards[s].path + " sequence " + info.name + ": " +
                              std::to_string(info.width) + "x" + std::to_string(info.height) +
                              " is smaller than the crop " + std::to_string(width_) + "x" + std::to_string(height_));
      }
      if (read_gt_ && !info.has_ground_truth) {
        throw InvalidArgument("shard " + shards[s].path + " sequence " + info.name +
                              " has no gt/ group (needed by the supervised baseline)");
      }
      const auto& P = info.pairs.pairs;
      for (size_t m = 0; m < P.size(); ++m) {
        if (size_t(m) < info.pairs.init_pose.size() && P[m][1] + (options_.frames - 2) <= info.num_frames - 1) {
          starts.push_back({int(q), int(m)});
        }
      }
    }
    if (starts.empty()) {
      throw InvalidArgument("shard " + shards[s].path + ": no pair can start a clip of " +
                            std::to_string(options_.frames) + " frames");
    }
    total += int64_t(starts.size());
    readers_.push_back(std::move(reader));
    starts_.push_back(std::move(starts));
  }
  if (width_ < 8 || height_ < 8) throw InvalidArgument("training crop must be at least 8x8");
  epoch_size_ = options_.epoch_size ? options_.epoch_size : total;
}

ClipLoader::~ClipLoader() = default;

std::vector<int64_t> ClipLoader::EpochSlots(int64_t epoch) const {
  const int64_t L = epoch_size_;
  const size_t S = starts_.size();
  double wsum = 0;
  for (const auto& s : specs_) wsum += s.weight;
  std::vector<int64_t> counts(S);
  int64_t used = 0;
  for (size_t s = 0; s < S; ++s) used += counts[s] = int64_t(std::floor(double(L) * specs_[s].weight / wsum));
  for (size_t s = 0; used < L; s = (s + 1) % S) ++counts[s], ++used;
  std::vector<int64_t> slots;
  slots.reserve(size_t(L));
  for (size_t s = 0; s < S; ++s) {
    const int64_t n = int64_t(starts_[s].size());
    std::vector<int64_t> perm(static_cast<size_t>(n));
    for (int64_t k = 0; k < n; ++k) perm[size_t(k)] = k;
    Rng rng(HashMix(seed_, HashMix(uint64_t(epoch), s + 1)));
    for (int64_t k = n - 1; k > 0; --k) std::swap(perm[size_t(k)], perm[size_t(rng.Int(k + 1))]);
    for (int64_t k = 0; k < counts[s]; ++k) slots.push_back((int64_t(s) << 40) | perm[size_t(k % n)]);
  }
  Rng rng(HashMix(seed_, HashMix(uint64_t(epoch), 0xE90C)));
  for (int64_t k = L - 1; k > 0; --k) std::swap(slots[size_t(k)], slots[size_t(rng.Int(k + 1))]);
  return slots;
}

ClipRef ClipLoader::Sample(int64_t global_index) const {
  TORCH_CHECK(global_index >= 0, "ClipLoader::Sample: negative index");
  const int64_t epoch = global_index / epoch_size_, pos = global_index % epoch_size_;
  int64_t code;
  {
    std::lock_guard<std::mutex> lock(epoch_mu_);
    if (cached_epoch_ != epoch) {
      cached_slots_ = EpochSlots(epoch);
      cached_epoch_ = epoch;
    }
    code = cached_slots_[size_t(pos)];
  }
  ClipRef ref;
  ref.shard = int(code >> 40);
  const Start st = starts_[size_t(ref.shard)][size_t(code & ((int64_t(1) << 40) - 1))];
  ref.sequence = st.sequence;
  ref.pair = st.pair;
  const data::ShardSequenceInfo& info = readers_[size_t(ref.shard)]->sequences()[size_t(st.sequence)];
  const auto& P = info.pairs.pairs;
  ref.frames = {P[size_t(st.pair)][0], P[size_t(st.pair)][1]};
  Rng rng(HashMix(seed_, HashMix(uint64_t(global_index), 0xC11F)));
  const int N = options_.frames;
  for (int k = 2; k < N; ++k) {
    const int prev = ref.frames.back();
    const int after = N - 1 - k;  // frames still to come after this one
    std::vector<int> cand;
    for (const auto& p : P)
      if (p[0] == prev && p[1] > prev && p[1] + after <= info.num_frames - 1) cand.push_back(p[1]);
    ref.frames.push_back(cand.empty() ? prev + 1 : cand[size_t(rng.Int(int64_t(cand.size())))]);
  }
  return ref;
}

namespace {

struct ClipTensors {
  at::Tensor images, prior, intrinsics, depth, dynamic;  // [N,3,H,W], [N,1,H,W], [N,4], [N,1,H,W] x2 (optional)
};

at::Tensor Grey(const at::Tensor& x) {  // [N,3,H,W] -> [N,1,H,W]
  return 0.299 * x.select(1, 0).unsqueeze(1) + 0.587 * x.select(1, 1).unsqueeze(1) +
         0.114 * x.select(1, 2).unsqueeze(1);
}

void Augment(ClipTensors* c, int out_w, int out_h, const AugmentOptions& a, Rng& rng) {
  const int64_t H = c->images.size(2), W = c->images.size(3);
  const double s = a.enabled ? rng.Uniform(a.min_scale, a.max_scale) : 1.0;
  const int64_t sH = std::max<int64_t>(out_h, int64_t(std::lround(double(H) * s)));
  const int64_t sW = std::max<int64_t>(out_w, int64_t(std::lround(double(W) * s)));
  if (sH != H || sW != W) {
    c->images = F::interpolate(c->images, F::InterpolateFuncOptions().size(std::vector<int64_t>{sH, sW})
                                              .mode(torch::kBilinear).align_corners(false));
    auto nearest = F::InterpolateFuncOptions().size(std::vector<int64_t>{sH, sW}).mode(torch::kNearest);
    c->prior = F::interpolate(c->prior, nearest);
    if (c->depth.defined()) c->depth = F::interpolate(c->depth, nearest);
    if (c->dynamic.defined()) c->dynamic = F::interpolate(c->dynamic, nearest);
    const double sx = double(sW) / double(W), sy = double(sH) / double(H);
    at::Tensor k = c->intrinsics.clone();
    k.select(1, 0).mul_(sx), k.select(1, 1).mul_(sy);
    k.select(1, 2).add_(0.5).mul_(sx).sub_(0.5), k.select(1, 3).add_(0.5).mul_(sy).sub_(0.5);
    c->intrinsics = k;
  }
  const int64_t x0 = a.enabled ? rng.Int(sW - out_w + 1) : (sW - out_w) / 2;
  const int64_t y0 = a.enabled ? rng.Int(sH - out_h + 1) : (sH - out_h) / 2;
  auto crop = [&](const at::Tensor& t) { return t.slice(2, y0, y0 + out_h).slice(3, x0, x0 + out_w).contiguous(); };
  c->images = crop(c->images);
  c->prior = crop(c->prior);
  if (c->depth.defined()) c->depth = crop(c->depth);
  if (c->dynamic.defined()) c->dynamic = crop(c->dynamic);
  c->intrinsics = c->intrinsics.clone();
  c->intrinsics.select(1, 2).sub_(double(x0));
  c->intrinsics.select(1, 3).sub_(double(y0));
  if (!a.enabled) return;
  // Photometric jitter, one draw per clip (all frames alike, so brightness constancy between frames holds).
  const double b = rng.Uniform(1 - a.brightness, 1 + a.brightness);
  const double ct = rng.Uniform(1 - a.contrast, 1 + a.contrast);
  const double sat = rng.Uniform(1 - a.saturation, 1 + a.saturation);
  const bool grey = rng.Uniform() < a.grey_probability;
  at::Tensor x = c->images * b;
  const at::Tensor mean = Grey(x).mean();
  x = (x - mean) * ct + mean;
  at::Tensor g = Grey(x);
  x = (x - g) * sat + g;
  if (grey) x = Grey(x).expand({-1, 3, -1, -1});
  c->images = x.clamp(0, 255).contiguous();
}

}  // namespace

Batch ClipLoader::Load(const std::vector<int64_t>& global_indices) const {
  TORCH_CHECK(!global_indices.empty(), "ClipLoader::Load: empty batch");
  const int N = options_.frames;
  std::vector<at::Tensor> images, priors, intr, poses, gt_poses, gt_disps, gt_dyn;
  bool all_dynamic = read_gt_;
  Batch batch;
  for (int64_t g : global_indices) {
    ClipRef ref = Sample(g);
    data::ShardReader& reader = *readers_[size_t(ref.shard)];
    const data::ShardSequenceInfo& info = reader.sequences()[size_t(ref.sequence)];
    std::vector<data::ShardFrame> frames = reader.ReadFrames(ref.sequence, ref.frames);
    ClipTensors c;
    std::vector<at::Tensor> im, pr, kk;
    for (const auto& f : frames) {
      im.push_back(torch::from_blob(const_cast<uint8_t*>(f.image.data.data()), {f.image.height, f.image.width, 3},
                                    torch::kUInt8).permute({2, 0, 1}).to(torch::kFloat32));
      pr.push_back((torch::from_blob(const_cast<uint8_t*>(f.prior_mask.data.data()),
                                     {1, f.prior_mask.height, f.prior_mask.width}, torch::kUInt8) > 0)
                       .to(torch::kFloat32));
      kk.push_back(torch::tensor({f.intrinsics.fx, f.intrinsics.fy, f.intrinsics.cx, f.intrinsics.cy},
                                 torch::kFloat64));
    }
    c.images = torch::stack(im);
    c.prior = torch::stack(pr);
    c.intrinsics = torch::stack(kk);
    at::Tensor gtp;
    if (read_gt_) {
      data::ShardGroundTruth gt = reader.OpenGroundTruth(ref.sequence);
      const std::vector<geo::Pose7> all = gt.Poses();
      std::vector<at::Tensor> dp, pp, mp;
      const bool has_dyn = gt.has_dynamic_mask();
      all_dynamic = all_dynamic && has_dyn;
      for (int f : ref.frames) {
        data::ImageF32 d = gt.Depth(f);
        at::Tensor dt = torch::from_blob(d.data.data(), {1, d.height, d.width}, torch::kFloat32).clone();
        dp.push_back(dt);
        if (has_dyn) {  // stored 1 = static: 1 - mask is "dynamic"
          data::ImageU8 m = gt.DynamicMask(f);
          mp.push_back((torch::from_blob(m.data.data(), {1, m.height, m.width}, torch::kUInt8) == 0)
                           .to(torch::kFloat32));
        }
        pp.push_back(torch::tensor(std::vector<double>(all[size_t(f)].begin(), all[size_t(f)].end()),
                                   torch::kFloat64));
      }
      c.depth = torch::stack(dp);
      if (has_dyn) c.dynamic = torch::stack(mp);
      gtp = torch::stack(pp).to(torch::kFloat32);
    }
    Rng rng(HashMix(seed_, HashMix(uint64_t(g), 0xA06)));
    Augment(&c, width_, height_, options_.augment, rng);
    images.push_back(c.images);
    priors.push_back(c.prior.squeeze(1));
    intr.push_back(c.intrinsics.to(torch::kFloat32));
    const geo::Pose7& p = info.pairs.init_pose[size_t(ref.pair)];
    std::vector<double> pv(p.begin(), p.end());
    if (options_.init_translation == ClipOptions::InitTranslation::kPairFlow) {
      // Image evidence only: the pair's mean LK flow and the focal length (no ground truth).
      const double flow = double(info.pairs.flow[size_t(ref.pair)]);
      const double fx = frames.front().intrinsics.fx;
      const double len = flow > 0 && fx > 0 ? flow / fx : 1.0;
      for (int k = 0; k < 3; ++k) pv[size_t(k)] *= len;
    }
    if (options_.init_translation == ClipOptions::InitTranslation::kIdentity) pv = {0, 0, 0, 0, 0, 0, 1};
    at::Tensor init = torch::tensor(pv, torch::kFloat64).to(torch::kFloat32);
    at::Tensor ident = torch::tensor({0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 1.f});
    at::Tensor pz = torch::stack(std::vector<at::Tensor>(size_t(N), init));
    pz[0].copy_(ident);
    poses.push_back(pz);
    if (read_gt_) {
      gt_poses.push_back(gtp);
      gt_disps.push_back(torch::where(c.depth > 0, 1.0 / c.depth.clamp_min(1e-6), torch::zeros_like(c.depth))
                             .squeeze(1));
      if (c.dynamic.defined()) gt_dyn.push_back(c.dynamic.squeeze(1));
    }
    batch.refs.push_back(std::move(ref));
  }
  batch.indices = global_indices;
  batch.clip.images = torch::stack(images);
  batch.clip.prior_mask = torch::stack(priors);
  batch.clip.intrinsics = torch::stack(intr);
  std::tie(batch.clip.ii, batch.clip.jj) = ClipEdges(N, options_.edge_radius);
  batch.init_poses = torch::stack(poses);
  if (read_gt_) {
    batch.gt_poses = torch::stack(gt_poses);
    batch.gt_disps = torch::stack(gt_disps);
    if (all_dynamic && gt_dyn.size() == global_indices.size()) batch.gt_dynamic = torch::stack(gt_dyn);
  }
  return batch;
}

Prefetcher::Prefetcher(const ClipLoader* loader, std::function<std::vector<int64_t>(int64_t)> indices,
                       int64_t first_step, int depth)
    : loader_(loader), indices_(std::move(indices)), next_step_(first_step), depth_(std::max(1, depth)) {
  thread_ = std::thread([this] { Loop(); });
}

Prefetcher::~Prefetcher() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void Prefetcher::Loop() {
  // Thread entry: every exception is captured and handed to the consumer.
  try {
    for (;;) {
      int64_t step;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return stop_ || int(queue_.size()) < depth_; });
        if (stop_) return;
        step = next_step_++;
      }
      Batch b = loader_->Load(indices_(step));
      {
        std::lock_guard<std::mutex> lock(mu_);
        queue_.push_back(std::move(b));
      }
      cv_.notify_all();
    }
  } catch (...) {
    std::lock_guard<std::mutex> lock(mu_);
    error_ = std::current_exception();
    cv_.notify_all();
  }
}

Batch Prefetcher::Next(double* wait_seconds) {
  const auto t0 = std::chrono::steady_clock::now();
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [&] { return !queue_.empty() || error_; });
  if (queue_.empty() && error_) std::rethrow_exception(error_);
  Batch b = std::move(queue_.front());
  queue_.pop_front();
  lock.unlock();
  cv_.notify_all();
  if (wait_seconds) wait_seconds[0] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return b;
}

}  // namespace train
}  // namespace d3flow
