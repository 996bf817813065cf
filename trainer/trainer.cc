// The training loop: data-parallel steps (broadcast, bucketed all-reduce), OneCycle, clipping, the non-finite
// guard, checkpoints/resume, SIGTERM handling, progress and Prometheus metrics.
#include "trainer/trainer.h"

#include <csignal>
#include <torch/torch.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <stdexcept>

#include "common/error.h"
#include "common/log.h"
#include "common/metrics.h"
#include "common/process_metrics.h"
#include "common/progress.h"
#include "core/ops/device_memory.h"
#include "trainer/amp.h"
#include "trainer/checkpoint.h"
#include "trainer/model.h"

namespace d3flow {
namespace train {

void TrainOptions::Validate() const {
  const char* o = "TrainOptions";
  D3FLOW_CHECK_OPTION(!shards.empty(), o, "shards", "(none)");
  D3FLOW_CHECK_OPTION(!output_dir.empty(), o, "output_dir", "(empty)");
  D3FLOW_CHECK_OPTION(steps >= 1, o, "steps", std::to_string(steps));
  D3FLOW_CHECK_OPTION(stop_after >= 0, o, "stop_after", std::to_string(stop_after));
  D3FLOW_CHECK_OPTION(max_seconds >= 0, o, "max_seconds", std::to_string(max_seconds));
  D3FLOW_CHECK_OPTION(batch_size >= 1, o, "batch_size", std::to_string(batch_size));
  // The identity start needs frame 1 free in the DBA, else it stays at zero motion.
  D3FLOW_CHECK_OPTION(clip.init_translation != ClipOptions::InitTranslation::kIdentity || model.ba_fixed_frames == 1,
                      o, "model.ba_fixed_frames", std::to_string(model.ba_fixed_frames) + " with init_translation identity");
  D3FLOW_CHECK_OPTION(lr > 0, o, "lr", std::to_string(lr));
  D3FLOW_CHECK_OPTION(weight_decay >= 0, o, "weight_decay", std::to_string(weight_decay));
  D3FLOW_CHECK_OPTION(pct_start > 0 && pct_start < 1, o, "pct_start", std::to_string(pct_start));
  D3FLOW_CHECK_OPTION(anneal == "linear" || anneal == "cos", o, "anneal", anneal);
  D3FLOW_CHECK_OPTION(clip_grad > 0, o, "clip_grad", std::to_string(clip_grad));
  D3FLOW_CHECK_OPTION(checkpoint_every >= 1, o, "checkpoint_every", std::to_string(checkpoint_every));
  D3FLOW_CHECK_OPTION(prefetch >= 1, o, "prefetch", std::to_string(prefetch));
  D3FLOW_CHECK_OPTION(device == "auto" || device == "cpu" || device == "cuda", o, "device", device);
  D3FLOW_CHECK_OPTION(bucket_mb > 0, o, "bucket_mb", std::to_string(bucket_mb));
  D3FLOW_CHECK_OPTION(metrics_port < 65536, o, "metrics_port", std::to_string(metrics_port));
  D3FLOW_CHECK_OPTION(threads >= 0, o, "threads", std::to_string(threads));
  D3FLOW_CHECK_OPTION(amp == "auto" || amp == "bf16" || amp == "off", o, "amp", amp + " (auto | bf16 | off)");
  D3FLOW_CHECK_OPTION(!(resume.size() && init.size()), o, "init", init + " (give --init or --resume, not both)");
  loss_options.Validate();
  supervised_options.Validate();
  model.Validate();
  clip.Validate();
  dist.Validate();
}

double OneCycleLr(int64_t step, int64_t total, double max_lr, double pct_start, bool cosine) {
  const double initial = max_lr / 25.0, final_lr = initial / 1e4;
  const double end1 = std::max(0.0, pct_start * double(total) - 1.0), end2 = double(total - 1);
  auto interp = [&](double a, double b, double pct) {
    return cosine ? b + (a - b) / 2.0 * (std::cos(M_PI * pct) + 1.0) : a + pct * (b - a);
  };
  const double t = double(step);
  if (t <= end1) return end1 <= 0 ? max_lr : interp(initial, max_lr, t / end1);
  if (end2 <= end1) return max_lr;
  return interp(max_lr, final_lr, std::min(1.0, (t - end1) / (end2 - end1)));
}

std::atomic<bool>& StopFlag() {
  static std::atomic<bool> flag{false};
  return flag;
}

namespace {
extern "C" void OnStopSignal(int) { StopFlag().store(true); }
}  // namespace

void InstallStopSignalHandlers() {
  std::signal(SIGTERM, OnStopSignal);
  std::signal(SIGINT, OnStopSignal);
  // A write to a dead peer's socket must fail the collective with an error, not kill this rank (Python, and so
  // torchrun's usual workers, ignore SIGPIPE too).
  std::signal(SIGPIPE, SIG_IGN);
}

namespace {

struct Metrics {
  explicit Metrics(metrics::Registry& r) : reg(r) {
    step_seconds = r.GetHistogram("d3flow_train_step_seconds", "Wall time of one training step");
    wait_seconds = r.GetHistogram("d3flow_dataloader_wait_seconds", "Time a step waited for its batch");
    allreduce_seconds = r.GetHistogram("d3flow_allreduce_seconds",
                                       "Time a step blocked on the gradient + control all-reduce after backward");
    backward_seconds = r.GetHistogram("d3flow_train_backward_seconds",
                                      "Time of backward (with overlap: including the hooks' all-reduce issues)");
    samples = r.GetCounter("d3flow_train_samples_total", "Clips trained on by this rank");
    steps = r.GetCounter("d3flow_train_steps_total", "Optimiser steps run by this rank (skipped ones included)");
    nonfinite = r.GetCounter("d3flow_train_nonfinite_steps_total", "Steps skipped for a non-finite loss/gradient");
    gpu_memory = r.GetGauge("d3flow_gpu_memory_bytes", "GPU memory allocated by this rank's tensors");
    gpu_memory_peak =
        r.GetGauge("d3flow_gpu_memory_peak_bytes", "Peak GPU memory allocated by this rank's tensors since start");
    lr = r.GetGauge("d3flow_train_learning_rate", "Learning rate of the last step");
  }
  metrics::Gauge* Loss(const std::string& term) {
    return reg.GetGauge("d3flow_train_loss", "Loss terms of the last step (rank average)", {{"term", term}});
  }
  metrics::Registry& reg;
  metrics::Histogram *step_seconds, *wait_seconds, *allreduce_seconds, *backward_seconds;
  metrics::Counter *samples, *steps, *nonfinite;
  metrics::Gauge *gpu_memory, *gpu_memory_peak, *lr;
};

// CUDA caching allocator's allocated bytes (aggregate pool): {current, peak since start}; zeros on the CPU.
std::pair<double, double> GpuMemoryBytes(const c10::Device& d) {
  if (!d.is_cuda()) return {0.0, 0.0};
  const ops::CudaMemoryStats s = ops::CudaMemory(d.has_index() ? d.index() : 0);
  return {double(s.allocated), double(s.allocated_peak)};
}

// The network's outputs in fp32 for the losses (autocast may leave some in bf16).
void EstimatesToFloat(std::vector<losses::Estimate>& est) {
  auto f = [](at::Tensor& t) {
    if (t.defined() && t.is_floating_point() && t.scalar_type() != at::kFloat && t.scalar_type() != at::kDouble) {
      t = t.to(at::kFloat);
    }
  };
  for (auto& e : est) f(e.poses), f(e.disps), f(e.optical_flow), f(e.mask_logits), f(e.dynamic_flow);
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

Batch ToDevice(Batch b, const c10::Device& d) {
  auto mv = [&](at::Tensor& t) {
    if (t.defined()) t = t.to(d);
  };
  mv(b.clip.images), mv(b.clip.prior_mask), mv(b.clip.intrinsics), mv(b.clip.ii), mv(b.clip.jj);
  mv(b.init_poses), mv(b.gt_poses), mv(b.gt_disps);
  return b;
}

void OptimizerStateTo(torch::optim::Adam& opt, const c10::Device& d) {
  for (auto& kv : opt.state()) {
    auto* s = dynamic_cast<torch::optim::AdamParamState*>(kv.second.get());
    if (!s) continue;
    s->exp_avg(s->exp_avg().to(d));
    s->exp_avg_sq(s->exp_avg_sq().to(d));
    if (s->max_exp_avg_sq().defined()) s->max_exp_avg_sq(s->max_exp_avg_sq().to(d));
  }
}

}  // namespace

Objective ParseObjective(const std::string& s) {
  if (s == "self") return Objective::kSelfSupervised;
  if (s == "supervised") return Objective::kSupervised;
  throw InvalidArgument("--loss '" + s + "': expected self (the paper's self-supervised objective) | supervised "
                        "(DROID's, reads gt/)");
}

const char* ObjectiveName(Objective o) { return o == Objective::kSupervised ? "supervised" : "self"; }

// Everything a run holds between steps; Trainer's setup fills it, Step and Checkpoint use it.
struct Trainer::Impl {
  TrainOptions o;
  c10::Device device{c10::kCPU};
  std::unique_ptr<Distributed> owned;
  Distributed* dist = nullptr;
  int rank = 0, world = 1;
  c10::ScalarType amp_dtype = c10::ScalarType::Undefined;
  TrainResult result;
  std::unique_ptr<Metrics> m;
  std::unique_ptr<metrics::MetricsServer> server;
  std::unique_ptr<Model> model;
  std::vector<at::Tensor> params;
  std::unique_ptr<torch::optim::Adam> optimizer;
  TrainState st;
  std::string resume;
  int64_t bucket_bytes = 0;
  std::unique_ptr<GradientSync> grad_sync;
  std::unique_ptr<ClipLoader> loader;
  std::unique_ptr<Prefetcher> prefetch;
  int64_t t0 = 0, S0 = 0, end = 0;
  std::ofstream csv;
  std::unique_ptr<ProgressBar> bar;
  std::vector<std::string> term_names;
  std::chrono::steady_clock::time_point run_start;

  void SetupDevice(Distributed* dist_in);
  void SetupMetrics();
  void SetupModel();
  void SetupData();
  losses::LossResult Loss(const Batch& batch, const std::vector<losses::Estimate>& est) const;
  bool Step();  // one optimiser step at st.step; true when any rank asked to stop
  void Checkpoint();
  void FinalParameters() {
    for (const auto& p : model->module().parameters()) result.final_parameters.push_back(p.detach().cpu().clone());
  }
};

void Trainer::Impl::SetupDevice(Distributed* dist_in) {
  const WorldInfo env = WorldInfo::FromEnv();
  device = PickDevice(o.device, o.threads, env.local_rank);
  dist = dist_in;
  if (!dist) {
    owned = Distributed::FromEnv(o.dist, device);
    dist = owned.get();
  }
  rank = dist->rank(), world = dist->world_size();
  result.rank = rank, result.world_size = world;
  result.backend = dist->backend();
  amp_dtype = ResolveAmp(o.amp, device.type());
  result.amp = AmpName(amp_dtype);
  D3FLOW_LOG(kInfo) << "rank " << rank << "/" << world << ": backend " << result.backend << ", device "
                    << device.str() << ", amp " << result.amp << ", objective " << ObjectiveName(o.objective)
                    << ", gradient all-reduce " << (o.overlap_allreduce ? "overlapped with backward" : "after backward");
}

void Trainer::Impl::SetupMetrics() {
  m = std::make_unique<Metrics>(metrics::DefaultRegistry());
  if (o.metrics_port < 0) return;
  const int port = o.metrics_port == 0 ? 0 : o.metrics_port + dist->local_rank();
  metrics::RegisterProcessMetrics(&metrics::DefaultRegistry());  // process_* (CPU, RSS, fds, start time)
  if (device.is_cuda()) ops::RegisterGpuMetrics(&metrics::DefaultRegistry(), device.index());  // d3flow_gpu_*
  server = std::make_unique<metrics::MetricsServer>(&metrics::DefaultRegistry(), o.metrics_host, port);
  metrics::DefaultRegistry()
      .GetGauge("d3flow_train_rank_info", "This process's place in the job (value 1)",
                {{"rank", std::to_string(rank)}, {"world_size", std::to_string(world)},
                 {"backend", result.backend}, {"amp", result.amp}})
      ->Set(1);
  D3FLOW_LOG(kInfo) << "rank " << rank << ": metrics on http://" << o.metrics_host << ":" << server->port()
                    << "/metrics";
}

// Model and optimiser. Every rank builds from the same seed; rank 0's values are broadcast anyway.
void Trainer::Impl::SetupModel() {
  torch::manual_seed(o.seed);
  ModelOptions mo = o.model;
  mo.static_flow_only =
      o.objective == Objective::kSelfSupervised && o.loss_options.variant == losses::Variant::kStaticFlow;
  model = MakeModel(mo);
  torch::nn::Module& module = model->module();
  module.to(device);
  module.train();
  params = module.parameters();
  optimizer = std::make_unique<torch::optim::Adam>(params, torch::optim::AdamOptions(o.lr).weight_decay(o.weight_decay));

  st.seed = int64_t(o.seed);
  resume = o.resume == "auto" ? LatestCheckpoint(o.output_dir) : o.resume;
  if (!resume.empty()) {
    st = LoadCheckpoint(resume, module, optimizer.get());
    OptimizerStateTo(*optimizer, device);
    if (uint64_t(st.seed) != o.seed) {
      D3FLOW_LOG(kWarning) << "resume: checkpoint seed " << st.seed << " differs from --seed " << o.seed
                           << "; keeping the checkpoint's";
    }
  } else if (!o.init.empty()) {
    const std::string kind = InitModel(o.init, module);
    D3FLOW_LOG(kInfo) << "initialised the model from " << o.init << " (" << kind
                      << " checkpoint; finetuning: fresh optimizer and schedule)";
  }
  st.world_size = world;
  st.total_steps = o.steps;
  bucket_bytes = int64_t(o.bucket_mb * 1024 * 1024);
  {
    std::vector<at::Tensor> all = module.parameters();
    for (auto& b : module.buffers()) all.push_back(b);
    BroadcastTensors(*dist, all, 0, bucket_bytes);
  }
  grad_sync = std::make_unique<GradientSync>(*dist, params, bucket_bytes, o.overlap_allreduce);
}

void Trainer::Impl::SetupData() {
  loader = std::make_unique<ClipLoader>(o.shards, o.clip, uint64_t(st.seed), o.objective == Objective::kSupervised);
  t0 = st.step, S0 = st.samples_seen;
  end = o.stop_after > 0 ? std::min(o.steps, o.stop_after) : o.steps;
  result.start_step = t0;
  result.end_step = t0;
  result.nonfinite_steps = st.nonfinite_steps;
  result.samples_seen = S0;
  if (t0 >= end) return;
  const int64_t B = o.batch_size, t_first = t0, s_first = S0;
  const int w = world, r = rank;
  auto indices = [=](int64_t t) {
    std::vector<int64_t> ix;
    for (int64_t i = 0; i < B; ++i) ix.push_back(s_first + (t - t_first) * w * B + r * B + i);
    return ix;
  };
  prefetch = std::make_unique<Prefetcher>(loader.get(), indices, t0, o.prefetch);
  if (rank == 0 && !o.loss_log.empty()) {
    csv.open(o.loss_log, resume.empty() ? std::ios::trunc : std::ios::app);
    csv.precision(17);
    if (!csv) {
      const std::filesystem::path dir = std::filesystem::path(o.loss_log).parent_path();
      throw IoError(o.loss_log, std::string("cannot write the loss log") +
                                    (!dir.empty() && !std::filesystem::is_directory(dir)
                                         ? " (its folder " + dir.string() + " does not exist)"
                                         : std::string(": ") + std::strerror(errno)));
    }
  }
  bar = std::make_unique<ProgressBar>("train", end - t0, o.progress && rank == 0);
  run_start = std::chrono::steady_clock::now();
}

losses::LossResult Trainer::Impl::Loss(const Batch& batch, const std::vector<losses::Estimate>& est) const {
  switch (o.objective) {
    case Objective::kSelfSupervised:
      return losses::SelfSupervisedLoss(batch.clip, est, o.loss_options);
    case Objective::kSupervised: {
      losses::GroundTruth gt{batch.gt_poses, batch.gt_disps, batch.clip.intrinsics};
      std::vector<losses::SupervisedEstimate> se;
      for (auto& e : est) se.push_back({e.poses, e.disps, at::Tensor()});
      return losses::SupervisedLoss(gt, se, batch.clip.ii, batch.clip.jj, o.supervised_options);
    }
  }
  throw std::logic_error("Trainer: unknown objective");
}

bool Trainer::Impl::Step() {
  const int64_t t = st.step;
  const auto step_start = std::chrono::steady_clock::now();
  const double lr = OneCycleLr(t, o.steps, o.lr, o.pct_start, o.anneal == "cos");
  for (auto& g : optimizer->param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
  double wait = 0;
  bool stop_all = false, skipped = false;
  double loss_avg = 0;
  try {
    Batch batch = ToDevice(prefetch->Next(&wait), device);
    optimizer->zero_grad();
    std::vector<losses::Estimate> est;
    {
      AutocastGuard autocast(device.type(), amp_dtype);  // the forward only; the DBA solve opts out inside
      est = model->Forward(batch);
    }
    EstimatesToFloat(est);  // losses in fp32
    const losses::LossResult r = Loss(batch, est);
    at::Tensor total = r.total;
    if (t == o.inject_nan_at_step && rank == 0) total = total * std::numeric_limits<double>::quiet_NaN();
    const double local_loss = total.item<double>();
    const bool local_finite = std::isfinite(local_loss);
    const auto bw_start = std::chrono::steady_clock::now();
    if (local_finite) {
      grad_sync->Arm(total);
      total.backward();
    }
    const double bw_s = Seconds(bw_start);
    m->backward_seconds->Observe(bw_s);
    result.backward_seconds += bw_s;
    if (term_names.empty())
      for (auto& kv : r.terms) term_names.push_back(kv.first);
    // Control values summed over ranks together with the gradients: loss, non-finite and stop votes, terms.
    const bool out_of_time = o.max_seconds > 0 && Seconds(run_start) > o.max_seconds;
    std::vector<double> ctl{local_finite ? local_loss : 0.0, local_finite ? 0.0 : 1.0,
                            StopFlag() || out_of_time ? 1.0 : 0.0};
    for (auto& kv : r.terms) ctl.push_back(local_finite ? kv.second.item<double>() : 0.0);
    std::vector<at::Tensor> control{torch::tensor(ctl, torch::kFloat64).to(device)};
    const auto ar_start = std::chrono::steady_clock::now();
    grad_sync->Finish();
    if ((t == t0 || t == t0 + 1) && grad_sync->num_buckets() > 0) {  // step t0 + 1: warmed-up timings
      std::string when;
      char buf[32];
      for (double s : grad_sync->issue_offsets_seconds()) {
        std::snprintf(buf, sizeof(buf), " %.3f", s);
        when += s < 0 ? std::string(" after") : std::string(buf);
      }
      D3FLOW_LOG(kInfo) << "rank " << rank << " step " << t << ": gradient sync: " << grad_sync->num_buckets()
                        << " bucket(s), " << grad_sync->issued_during_backward() << " issued during backward"
                        << (grad_sync->overlap() ? "" : " (overlap off)") << "; backward " << bw_s
                        << " s, bucket issue times (s after backward start):" << when;
    }
    dist->AllReduceSum(control);
    const double ar_s = Seconds(ar_start);
    m->allreduce_seconds->Observe(ar_s);
    result.allreduce_seconds += ar_s;
    const at::Tensor c = control[0].cpu();
    auto ca = c.accessor<double, 1>();
    const bool nonfinite_any = ca[1] > 0;
    stop_all = ca[2] > 0;
    const double gnorm = torch::nn::utils::clip_grad_norm_(params, o.clip_grad);
    skipped = nonfinite_any || !std::isfinite(gnorm);
    if (skipped) {
      if (!o.skip_nonfinite) throw std::runtime_error("non-finite loss or gradient (guard disabled)");
      optimizer->zero_grad();
      ++st.nonfinite_steps;
      m->nonfinite->Inc();
      D3FLOW_LOG(kWarning) << "step " << t << ": non-finite loss/gradient, step skipped (" << st.nonfinite_steps
                           << " so far)";
    } else {
      optimizer->step();
    }
    loss_avg = skipped ? std::numeric_limits<double>::quiet_NaN() : ca[0] / world;
    m->Loss("total")->Set(loss_avg);
    for (size_t k = 0; k < term_names.size(); ++k) m->Loss(term_names[k])->Set(ca[3 + int64_t(k)] / world);
    if (csv.is_open()) {
      csv << t << "," << loss_avg;
      for (size_t k = 0; k < term_names.size(); ++k) csv << "," << ca[3 + int64_t(k)] / world;
      csv << "," << lr << "," << (skipped ? 1 : 0) << "\n";
      csv.flush();
    }
  } catch (const InvalidArgument&) {
    throw;
  } catch (const IoError&) {
    throw;
  } catch (const c10::Error& e) {
    throw std::runtime_error("training step " + std::to_string(t) + " failed on rank " + std::to_string(rank) +
                             " of " + std::to_string(world) + ": " + e.what_without_backtrace());
  } catch (const std::exception& e) {
    throw std::runtime_error("training step " + std::to_string(t) + " failed on rank " + std::to_string(rank) +
                             " of " + std::to_string(world) + ": " + e.what());
  }
  const int64_t B = o.batch_size;
  st.step = t + 1;
  st.samples_seen = S0 + (t + 1 - t0) * world * B;
  result.end_step = st.step;
  result.samples_seen = st.samples_seen;
  result.nonfinite_steps = st.nonfinite_steps;
  result.losses.push_back(loss_avg);
  m->steps->Inc();
  m->samples->Inc(double(B));
  m->wait_seconds->Observe(wait);
  m->lr->Set(lr);
  const auto gpu_mem = GpuMemoryBytes(device);
  m->gpu_memory->Set(gpu_mem.first);
  m->gpu_memory_peak->Set(gpu_mem.second);
  result.peak_gpu_memory_bytes = gpu_mem.second;
  const double step_s = Seconds(step_start);
  m->step_seconds->Observe(step_s);
  result.step_seconds.push_back(step_s);
  result.wait_seconds.push_back(wait);
  char suffix[128];
  std::snprintf(suffix, sizeof(suffix), "loss %.4f lr %.2e %.2f s/step wait %.3f s", loss_avg, lr, step_s, wait);
  bar->Update(st.step - t0, suffix);
  return stop_all;
}

void Trainer::Impl::Checkpoint() {
  if (rank != 0) return;
  SaveCheckpoint(o.output_dir, model->module(), optimizer.get(), st, o.keep_checkpoints);
  result.last_checkpoint = CheckpointPath(o.output_dir, st.step);
}

Trainer::Trainer(const TrainOptions& options, Distributed* dist) : impl_(std::make_unique<Impl>()) {
  options.Validate();
  impl_->o = options;
  impl_->SetupDevice(dist);
  impl_->SetupMetrics();
  impl_->SetupModel();
  impl_->SetupData();
}

Trainer::~Trainer() = default;

bool Trainer::Done() const { return impl_->st.step >= impl_->end; }
int64_t Trainer::step() const { return impl_->st.step; }
bool Trainer::Step() { return impl_->Step(); }
void Trainer::Checkpoint() { impl_->Checkpoint(); }

TrainResult Trainer::Run() {
  Impl& s = *impl_;
  if (Done()) {
    s.FinalParameters();
    return s.result;
  }
  while (!Done()) {
    const bool stop_all = Step();
    if (s.st.step % s.o.checkpoint_every == 0 || stop_all || Done()) Checkpoint();
    if (stop_all) {
      s.result.stopped = true;
      D3FLOW_LOG(kInfo) << "rank " << s.rank << ": stop requested; checkpointed at step " << s.st.step;
      break;
    }
  }
  s.bar->Finish();
  s.dist->Barrier();  // nobody leaves before rank 0's last checkpoint is on disk
  s.FinalParameters();
  return s.result;
}

TrainResult RunTraining(const TrainOptions& o, Distributed* dist) { return Trainer(o, dist).Run(); }

}  // namespace train
}  // namespace d3flow
