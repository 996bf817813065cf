// The only file that touches c10d: TCPStore/PrefixStore rendezvous, ProcessGroupGloo / ProcessGroupNCCL, and the
// bucketed gradient all-reduce built on them. Everything version-specific is here (LibTorch 1.13 and 2.x).
//
// API differences handled: in 1.13 the process groups derive from c10d::ProcessGroup and return
// ProcessGroup::Work, in 2.x they derive from c10d::Backend and return c10d::Work -- we hold the concrete class
// (templated below) and use `auto` for the work handles. ProcessGroupGloo.hpp / ProcessGroupNCCL.hpp compile
// only with USE_C10D_GLOO / USE_C10D_NCCL defined; CMake defines D3FLOW_HAVE_C10D_GLOO/NCCL after checking
// that the headers (and gloo's / nccl's) exist, and we define the USE_ macros here.
#if defined(D3FLOW_HAVE_C10D_GLOO) && !defined(USE_C10D_GLOO)
#define USE_C10D_GLOO
#endif
#if defined(D3FLOW_HAVE_C10D_NCCL) && !defined(USE_C10D_NCCL)
#define USE_C10D_NCCL
#endif

#include "trainer/distributed.h"

#include <torch/csrc/autograd/function.h>
#include <torch/csrc/autograd/variable.h>
#include <torch/torch.h>

#include <chrono>
#include <cstdlib>
#include <unordered_set>

#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <torch/csrc/distributed/c10d/Types.hpp>
#ifdef D3FLOW_HAVE_C10D_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#ifdef D3FLOW_HAVE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include "common/error.h"
#include "common/log.h"

namespace d3flow {
namespace train {

void DistributedOptions::Validate() const {
  const char* o = "DistributedOptions";
  D3FLOW_CHECK_OPTION(timeout_s > 0, o, "timeout_s", std::to_string(timeout_s));
  D3FLOW_CHECK_OPTION(backend == "auto" || backend == "gloo" || backend == "nccl", o, "backend", backend);
}

namespace {

std::string Env(const char* name, const std::string& fallback = "") {
  const char* v = std::getenv(name);
  return v ? std::string(v) : fallback;
}

int EnvInt(const char* name, int fallback) {
  const std::string s = Env(name);
  if (s.empty()) return fallback;
  try {
    size_t pos = 0;
    const int v = std::stoi(s, &pos);
    if (pos != s.size()) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw InvalidArgument(std::string("environment variable ") + name + "='" + s + "' is not an integer");
  }
}

class DonePending : public Distributed::Pending {
 public:
  void Wait() override {}
};

class LocalDistributed : public Distributed {
 public:
  LocalDistributed() { info_ = WorldInfo(); }
  std::string backend() const override { return "local"; }
  std::unique_ptr<Pending> AllReduceSumAsync(const at::Tensor&) override { return std::make_unique<DonePending>(); }
  void AllReduceSum(std::vector<at::Tensor>&) override {}
  void Broadcast(std::vector<at::Tensor>&, int) override {}
  void Barrier() override {}
};

// A c10d work handle (1.13: c10::intrusive_ptr<ProcessGroup::Work>, 2.x: c10::intrusive_ptr<c10d::Work>) with
// the argument vector it was issued with (kept alive until the work is done).
template <typename WorkPtr>
class C10dPending : public Distributed::Pending {
 public:
  C10dPending(std::vector<at::Tensor> args, WorkPtr work, std::chrono::milliseconds timeout)
      : args_(std::move(args)), work_(std::move(work)), timeout_(timeout) {}
  void Wait() override { work_->wait(timeout_); }

 private:
  std::vector<at::Tensor> args_;
  WorkPtr work_;
  std::chrono::milliseconds timeout_;
};

// A c10d process group of concrete type PG (ProcessGroupGloo / ProcessGroupNCCL).
template <typename PG>
class C10dDistributed : public Distributed {
 public:
  C10dDistributed(WorldInfo info, c10::intrusive_ptr<c10d::Store> store, c10::intrusive_ptr<PG> pg,
                  std::string name, c10::Device device, std::chrono::milliseconds timeout)
      : store_(std::move(store)), pg_(std::move(pg)), name_(std::move(name)), device_(device), timeout_(timeout) {
    info_ = std::move(info);
  }
  std::string backend() const override { return name_; }

  std::unique_ptr<Pending> AllReduceSumAsync(const at::Tensor& tensor) override {
    std::vector<at::Tensor> args{tensor};
    c10d::AllreduceOptions opts;
    opts.timeout = timeout_;
    std::lock_guard<std::mutex> lock(issue_mu_);
    auto work = pg_->allreduce(args, opts);
    return std::make_unique<C10dPending<decltype(work)>>(std::move(args), std::move(work), timeout_);
  }

  void AllReduceSum(std::vector<at::Tensor>& tensors) override {
    std::lock_guard<std::mutex> lock(issue_mu_);
    std::vector<std::vector<at::Tensor>> args(tensors.size());
    std::vector<decltype(pg_->allreduce(args[0]))> works;
    for (size_t i = 0; i < tensors.size(); ++i) {
      args[i] = {tensors[i]};
      c10d::AllreduceOptions opts;
      opts.timeout = timeout_;
      works.push_back(pg_->allreduce(args[i], opts));
    }
    for (auto& w : works) w->wait(timeout_);
  }

  void Broadcast(std::vector<at::Tensor>& tensors, int root) override {
    std::lock_guard<std::mutex> lock(issue_mu_);
    std::vector<std::vector<at::Tensor>> args(tensors.size());
    std::vector<decltype(pg_->broadcast(args[0]))> works;
    for (size_t i = 0; i < tensors.size(); ++i) {
      args[i] = {tensors[i]};
      c10d::BroadcastOptions opts;
      opts.rootRank = root;
      opts.timeout = timeout_;
      works.push_back(pg_->broadcast(args[i], opts));
    }
    for (auto& w : works) w->wait(timeout_);
  }

  void Barrier() override {
    std::vector<at::Tensor> t{torch::ones({1}, torch::TensorOptions().device(device_))};
    AllReduceSum(t);
    const double n = t[0].item<double>();
    if (n != double(info_.world_size)) {
      throw std::runtime_error("barrier: " + std::to_string(n) + " of " + std::to_string(info_.world_size) +
                               " ranks answered");
    }
  }

 private:
  c10::intrusive_ptr<c10d::Store> store_;
  c10::intrusive_ptr<PG> pg_;
  std::string name_;
  c10::Device device_;
  std::chrono::milliseconds timeout_;
  std::mutex issue_mu_;  // collectives are numbered in issue order: one issuing thread at a time
};

}  // namespace

WorldInfo WorldInfo::FromEnv() {
  WorldInfo w;
  w.world_size = EnvInt("WORLD_SIZE", 1);
  w.rank = EnvInt("RANK", 0);
  w.local_rank = EnvInt("LOCAL_RANK", 0);
  w.master_addr = Env("MASTER_ADDR", "127.0.0.1");
  w.master_port = EnvInt("MASTER_PORT", 29500);
  const std::string agent = Env("TORCHELASTIC_USE_AGENT_STORE");
  w.agent_store = agent == "True" || agent == "true" || agent == "1";
  w.restart_count = EnvInt("TORCHELASTIC_RESTART_COUNT", 0);
  if (w.world_size < 1) throw InvalidArgument("WORLD_SIZE=" + std::to_string(w.world_size) + ": must be >= 1");
  if (w.rank < 0 || w.rank >= w.world_size) {
    throw InvalidArgument("RANK=" + std::to_string(w.rank) + ": must be in [0, WORLD_SIZE=" +
                          std::to_string(w.world_size) + ")");
  }
  if (w.local_rank < 0) throw InvalidArgument("LOCAL_RANK=" + std::to_string(w.local_rank) + ": must be >= 0");
  if (w.master_port <= 0 || w.master_port > 65535) {
    throw InvalidArgument("MASTER_PORT=" + std::to_string(w.master_port) + ": must be in [1, 65535]");
  }
  return w;
}

std::unique_ptr<Distributed> Distributed::Local() { return std::make_unique<LocalDistributed>(); }

std::unique_ptr<Distributed> Distributed::FromEnv(const DistributedOptions& options, const c10::Device& device) {
  options.Validate();
  WorldInfo info = WorldInfo::FromEnv();
  if (info.world_size == 1 && options.backend == "auto") return Local();
  const auto timeout = std::chrono::milliseconds(int64_t(options.timeout_s * 1000));
  const std::string where = info.master_addr + ":" + std::to_string(info.master_port);

  c10::intrusive_ptr<c10d::Store> store;
  try {
    c10d::TCPStoreOptions so;
    so.port = uint16_t(info.master_port);
    so.isServer = info.rank == 0 && !info.agent_store;
    so.waitWorkers = false;
    so.timeout = timeout;
    store = c10::make_intrusive<c10d::TCPStore>(info.master_addr, so);
    if (info.agent_store) {
      store = c10::make_intrusive<c10d::PrefixStore>("/worker/attempt_" + std::to_string(info.restart_count), store);
    }
  } catch (const std::exception& e) {
    throw std::runtime_error("rendezvous with the TCPStore at " + where + " (rank " + std::to_string(info.rank) +
                             " of " + std::to_string(info.world_size) + ") failed: " + e.what());
  }

  std::string backend = options.backend;
  if (backend == "auto") backend = device.is_cuda() ? "nccl" : "gloo";
  if (backend == "gloo") {
#ifdef D3FLOW_HAVE_C10D_GLOO
    auto opts = c10d::ProcessGroupGloo::Options::create(timeout);
    const std::string ifname = Env("GLOO_SOCKET_IFNAME"), host = Env("D3FLOW_GLOO_HOSTNAME");
    if (!ifname.empty()) {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    } else if (!host.empty()) {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(host));
    } else {
      opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    }
    opts->threads = 2;
    try {
      auto pg = c10::make_intrusive<c10d::ProcessGroupGloo>(store, info.rank, info.world_size, opts);
      D3FLOW_LOG(kInfo) << "distributed: gloo rank " << info.rank << "/" << info.world_size << " via " << where;
      return std::make_unique<C10dDistributed<c10d::ProcessGroupGloo>>(info, store, pg, "gloo", device, timeout);
    } catch (const std::exception& e) {
      throw std::runtime_error("creating the Gloo process group (rank " + std::to_string(info.rank) + " of " +
                               std::to_string(info.world_size) + ", store " + where + ") failed: " + e.what());
    }
#else
    throw InvalidArgument("distributed backend gloo: this LibTorch build has no ProcessGroupGloo headers "
                          "(CPU multi-process training needs Gloo; use --device cuda with NCCL)");
#endif
  }
  if (backend == "nccl") {
#ifdef D3FLOW_HAVE_C10D_NCCL
    if (!device.is_cuda()) throw InvalidArgument("distributed backend nccl needs --device cuda");
    auto opts = c10d::ProcessGroupNCCL::Options::create();
    opts->timeout = timeout;
    try {
      auto pg = c10::make_intrusive<c10d::ProcessGroupNCCL>(store, info.rank, info.world_size, opts);
      D3FLOW_LOG(kInfo) << "distributed: nccl rank " << info.rank << "/" << info.world_size << " via " << where;
      return std::make_unique<C10dDistributed<c10d::ProcessGroupNCCL>>(info, store, pg, "nccl", device, timeout);
    } catch (const std::exception& e) {
      throw std::runtime_error("creating the NCCL process group (rank " + std::to_string(info.rank) + ") failed: " +
                               e.what());
    }
#else
    throw InvalidArgument("distributed backend nccl: this build has no ProcessGroupNCCL (needs a CUDA LibTorch "
                          "and nccl.h)");
#endif
  }
  throw InvalidArgument("distributed backend '" + backend + "': expected auto | gloo | nccl");
}

namespace {

// Groups tensor indices into buckets of one dtype and at most ~bucket_bytes each (a tensor larger than the
// bucket gets a bucket of its own).
std::vector<std::vector<size_t>> Buckets(const std::vector<at::Tensor>& ts, int64_t bucket_bytes) {
  std::vector<std::vector<size_t>> out;
  int64_t bytes = 0;
  for (size_t i = 0; i < ts.size(); ++i) {
    const int64_t b = ts[i].numel() * int64_t(ts[i].element_size());
    if (out.empty() || bytes + b > bucket_bytes || ts[out.back().front()].scalar_type() != ts[i].scalar_type()) {
      out.emplace_back();
      bytes = 0;
    }
    out.back().push_back(i);
    bytes += b;
  }
  return out;
}

// flat buckets <-> tensors
std::vector<at::Tensor> Flatten(const std::vector<at::Tensor>& ts, const std::vector<std::vector<size_t>>& buckets) {
  std::vector<at::Tensor> flats;
  for (const auto& b : buckets) {
    std::vector<at::Tensor> parts;
    for (size_t i : b) parts.push_back(ts[i].reshape({-1}));
    flats.push_back(torch::cat(parts).contiguous());
  }
  return flats;
}

void Unflatten(const std::vector<at::Tensor>& flats, const std::vector<at::Tensor>& ts,
               const std::vector<std::vector<size_t>>& buckets) {
  for (size_t k = 0; k < buckets.size(); ++k) {
    int64_t off = 0;
    for (size_t i : buckets[k]) {
      const int64_t n = ts[i].numel();
      ts[i].copy_(flats[k].narrow(0, off, n).view(ts[i].sizes()));
      off += n;
    }
  }
}

}  // namespace

GradientSync::GradientSync(Distributed& dist, std::vector<at::Tensor> params, int64_t bucket_bytes, bool overlap)
    : dist_(dist), params_(std::move(params)), overlap_(overlap), active_(dist.backend() != "local") {
  if (!active_) return;
  // Reverse parameter order: backward produces the last layers' gradients first.
  std::vector<at::Tensor> reversed(params_.rbegin(), params_.rend());
  const size_t n = params_.size();
  bucket_of_.assign(n, 0);
  offset_of_.assign(n, 0);
  arrived_.assign(n, 0);
  for (const auto& idx : Buckets(reversed, bucket_bytes)) {
    Bucket b;
    int64_t off = 0;
    for (size_t r : idx) {
      const size_t i = n - 1 - r;
      b.params.push_back(i);
      bucket_of_[i] = buckets_.size();
      offset_of_[i] = off;
      off += params_[i].numel();
    }
    const at::Tensor& first = params_[b.params.front()];
    b.flat = torch::zeros({off}, torch::TensorOptions().dtype(first.scalar_type()).device(first.device()));
    buckets_.push_back(std::move(b));
  }
  if (overlap_) {
    for (size_t i = 0; i < n; ++i) {
      if (!params_[i].requires_grad()) continue;  // never gets a gradient: a zero slot
      const unsigned h = params_[i].register_hook([this, i](const at::Tensor& grad) { OnGradient(i, grad); });
      hooks_.emplace_back(i, h);
    }
  }
}

GradientSync::~GradientSync() {
  for (const auto& h : hooks_) params_[h.first].remove_hook(h.second);
}

void GradientSync::Arm(const at::Tensor& loss) {
  if (!active_ || !overlap_) return;
  // The gradient accumulators reachable from the loss: only those parameters' hooks will fire.
  std::unordered_set<const torch::autograd::Node*> reached;
  std::vector<torch::autograd::Node*> stack;
  if (loss.defined() && loss.grad_fn()) stack.push_back(loss.grad_fn().get());
  while (!stack.empty()) {
    torch::autograd::Node* node = stack.back();
    stack.pop_back();
    if (!reached.insert(node).second) continue;
    for (const auto& edge : node->next_edges()) {
      if (edge.function) stack.push_back(edge.function.get());
    }
  }
  std::lock_guard<std::mutex> lock(mu_);
  std::fill(arrived_.begin(), arrived_.end(), 0);
  for (const auto& h : hooks_) {  // expected through its hook
    const auto acc = torch::autograd::impl::try_get_grad_accumulator(params_[h.first]);
    if (acc && reached.count(acc.get())) arrived_[h.first] = 2;
  }
  torch::NoGradGuard no_grad;
  for (auto& b : buckets_) {
    b.missing = 0;
    b.pending.reset();
    for (size_t i : b.params) {
      if (arrived_[i] == 2) {
        arrived_[i] = 0;
        ++b.missing;
      } else {  // no hook (requires_grad off) or outside this loss's graph: its gradient is zero, now
        b.flat.narrow(0, offset_of_[i], params_[i].numel()).zero_();
        arrived_[i] = 1;
      }
    }
  }
  next_ = 0;
  issued_in_hooks_ = 0;
  issue_offsets_.assign(buckets_.size(), -1.0);
  armed_at_ = std::chrono::steady_clock::now();
  armed_ = true;
}

void GradientSync::IssueReadyLocked() {
  while (next_ < buckets_.size() && buckets_[next_].missing == 0) {
    buckets_[next_].pending = dist_.AllReduceSumAsync(buckets_[next_].flat);
    if (armed_) {
      ++issued_in_hooks_;
      issue_offsets_[next_] = std::chrono::duration<double>(std::chrono::steady_clock::now() - armed_at_).count();
    }
    ++next_;
  }
}

void GradientSync::OnGradient(size_t i, const at::Tensor& grad) {
  std::lock_guard<std::mutex> lock(mu_);
  if (!armed_) return;
  Bucket& b = buckets_[bucket_of_[i]];
  at::Tensor slot = b.flat.narrow(0, offset_of_[i], params_[i].numel()).view(params_[i].sizes());
  torch::NoGradGuard no_grad;
  if (arrived_[i]) {  // a second backward through this parameter before Finish()
    if (b.pending) {
      throw std::logic_error("GradientSync: a second gradient of parameter " + std::to_string(i) +
                             " arrived after its bucket was issued (call Finish() after each backward)");
    }
    if (grad.defined()) slot.add_(grad);
    return;
  }
  if (grad.defined()) {
    slot.copy_(grad);
  } else {
    slot.zero_();
  }
  arrived_[i] = 1;
  --b.missing;
  IssueReadyLocked();
}

void GradientSync::Finish() {
  if (!active_) return;
  torch::NoGradGuard no_grad;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!armed_) {  // post-backward (or overlap without Arm()): nothing collected yet
      std::fill(arrived_.begin(), arrived_.end(), 0);
      for (auto& b : buckets_) b.pending.reset();
      next_ = 0;
      issued_in_hooks_ = 0;
      issue_offsets_.assign(buckets_.size(), -1.0);
    }
    armed_ = false;
    // Open buckets, in order: gradients that did not arrive through a hook come from .grad (post-backward), or
    // are zeros (a parameter outside this step's graph, or a rank that skipped backward).
    for (size_t k = next_; k < buckets_.size(); ++k) {
      Bucket& b = buckets_[k];
      for (size_t i : b.params) {
        if (arrived_[i]) continue;
        at::Tensor slot = b.flat.narrow(0, offset_of_[i], params_[i].numel()).view(params_[i].sizes());
        const at::Tensor g = params_[i].grad();
        if (g.defined()) {
          slot.copy_(g);
        } else {
          slot.zero_();
        }
        arrived_[i] = 1;
      }
      b.missing = 0;
    }
    IssueReadyLocked();
  }
  const double world = double(dist_.world_size());
  for (auto& b : buckets_) {
    b.pending->Wait();
    b.pending.reset();
    b.flat.div_(world);
    for (size_t i : b.params) {
      at::Tensor p = params_[i];
      if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
      p.mutable_grad().copy_(b.flat.narrow(0, offset_of_[i], p.numel()).view(p.sizes()));
    }
  }
}

std::vector<double> GradientSync::issue_offsets_seconds() const {
  std::lock_guard<std::mutex> lock(mu_);
  return issue_offsets_;
}

void AllReduceGradients(Distributed& dist, const std::vector<at::Tensor>& params, int64_t bucket_bytes) {
  GradientSync sync(dist, params, bucket_bytes, /*overlap=*/false);
  sync.Finish();
}

void BroadcastTensors(Distributed& dist, const std::vector<at::Tensor>& tensors, int root, int64_t bucket_bytes) {
  if (dist.world_size() == 1 || tensors.empty()) return;
  torch::NoGradGuard no_grad;
  const auto buckets = Buckets(tensors, bucket_bytes);
  std::vector<at::Tensor> flats = Flatten(tensors, buckets);
  dist.Broadcast(flats, root);
  Unflatten(flats, tensors, buckets);
}

struct StoreServer::Impl {
  c10::intrusive_ptr<c10d::TCPStore> store;
};

StoreServer::StoreServer(int port, double timeout_s) : impl_(std::make_unique<Impl>()) {
  c10d::TCPStoreOptions so;
  so.port = uint16_t(port);
  so.isServer = true;
  so.waitWorkers = false;
  so.timeout = std::chrono::milliseconds(int64_t(timeout_s * 1000));
  try {
    impl_->store = c10::make_intrusive<c10d::TCPStore>("0.0.0.0", so);
  } catch (const std::exception& e) {
    throw std::runtime_error("hosting a TCPStore on port " + std::to_string(port) + " failed: " + e.what());
  }
}

StoreServer::~StoreServer() = default;

int StoreServer::port() const { return int(impl_->store->getPort()); }

}  // namespace train
}  // namespace d3flow
