// Data-parallel collectives behind a small interface, so that all c10d usage (whose headers and API changed
// between LibTorch 1.13 and 2.x) stays in trainer/distributed.cc.
//
// Rendezvous from torchrun's environment (docs/architecture.md §10): MASTER_ADDR, MASTER_PORT, RANK, WORLD_SIZE,
// LOCAL_RANK. Rank 0 hosts the TCPStore and the other ranks connect as clients -- except with
// TORCHELASTIC_USE_AGENT_STORE=True (torchrun's agent already hosts it), where every rank is a client and keys
// live under PrefixStore("/worker/attempt_<TORCHELASTIC_RESTART_COUNT>"). Backend: NCCL for CUDA tensors,
// Gloo for CPU tensors (each only when this LibTorch build has it; otherwise a clear error).
// Gloo binds to GLOO_SOCKET_IFNAME (an interface) or D3FLOW_GLOO_HOSTNAME (an address) when set, else to the
// address of the host name (loopback as a fallback), as PyTorch does.
// With WORLD_SIZE unset or 1 and backend "auto", FromEnv returns a single-process instance whose collectives
// are no-ops; an explicit backend ("gloo" / "nccl") with WORLD_SIZE=1 builds a real one-rank process group (the
// collectives then run through that backend -- how the one-GPU NCCL test exercises NCCL).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

namespace d3flow {
namespace train {

struct DistributedOptions {
  double timeout_s = 300;       // store and collective timeout; a dead peer fails a collective within it (> 0)
  std::string backend = "auto"; // auto (nccl on cuda, gloo on cpu) | gloo | nccl
  void Validate() const;        // InvalidArgument naming the field and the violated constraint
};

// Where this process sits in the job (parsed from the environment; InvalidArgument naming the variable on bad
// values).
struct WorldInfo {
  int rank = 0, world_size = 1, local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  bool agent_store = false;  // TORCHELASTIC_USE_AGENT_STORE=True
  int restart_count = 0;     // TORCHELASTIC_RESTART_COUNT
  static WorldInfo FromEnv();
};

class Distributed {
 public:
  virtual ~Distributed() = default;
  // Joins the job described by the environment. device: where the collectives' tensors live.
  // Throws d3flow::InvalidArgument (bad environment / unavailable backend) or std::runtime_error (rendezvous
  // failed or timed out, naming MASTER_ADDR:MASTER_PORT).
  static std::unique_ptr<Distributed> FromEnv(const DistributedOptions& options, const c10::Device& device);
  // Single process, no c10d.
  static std::unique_ptr<Distributed> Local();

  int rank() const { return info_.rank; }
  int world_size() const { return info_.world_size; }
  int local_rank() const { return info_.local_rank; }
  const WorldInfo& info() const { return info_; }
  virtual std::string backend() const = 0;

  // A collective in flight; Wait() blocks until it is done (throws what the collective failed with, e.g. a
  // dead peer or the timeout). Destroying it without Wait() abandons the result (only on error paths).
  class Pending {
   public:
    virtual ~Pending() = default;
    virtual void Wait() = 0;
  };
  // In-place sum over ranks of `tensor` (contiguous, on the device), issued now and completed by Wait(). Every
  // rank must issue its collectives in the same order. Thread-safe with respect to other issues (the overlapped
  // gradient sync issues from autograd's backward thread).
  virtual std::unique_ptr<Pending> AllReduceSumAsync(const at::Tensor& tensor) = 0;
  // In-place sum over ranks of every tensor (contiguous, on the device); all are issued, then waited for.
  virtual void AllReduceSum(std::vector<at::Tensor>& tensors) = 0;
  // In-place broadcast of every tensor from `root`.
  virtual void Broadcast(std::vector<at::Tensor>& tensors, int root) = 0;
  // All ranks reach this point (a one-element all-reduce, which both backends implement on any device).
  virtual void Barrier() = 0;

 protected:
  WorldInfo info_;
};

// Averages the gradients of `params` over ranks in buckets: gradients are packed into flat buffers of about
// bucket_bytes each (one dtype per bucket) in reverse parameter order -- roughly the order backward produces
// them -- and every bucket is all-reduced (summed), divided by the world size and copied back into the
// parameters' .grad. Missing gradients count as zeros (and are created). No-op for the local (single-process)
// instance.
//
// Two ways to run it, with bit-identical results (same buckets, same collectives, same order; only the time of
// issue differs):
//  * post-backward (overlap = false): Finish() after backward packs every .grad, issues all buckets, waits.
//  * overlapped (overlap = true): a hook on each parameter (Tensor::register_hook, called by autograd with the
//    parameter's complete gradient just before it is accumulated into .grad) copies the gradient into its
//    bucket; a bucket is issued as soon as all its gradients have arrived and every earlier bucket has been
//    issued (buckets go out in index order on every rank, as collectives must match across ranks), so the
//    all-reduce of late layers runs while backward still computes early layers' gradients. Finish() issues the
//    buckets still open (parameters without a gradient: zeros), waits for all, averages and writes .grad.
// Use: Arm(loss) right before loss.backward() (only needed with overlap), backward, Finish(). Arm walks loss's
// autograd graph and counts parameters outside it as zero-gradient from the start (like DDP's
// find_unused_parameters), so a bucket holding one -- e.g. the dynamic heads under the SF ablation -- need not
// wait for Finish(). The hooks do nothing unless armed; a rank that skips backward (non-finite loss) just calls
// Finish(), which issues every bucket in the same order. Expects .grad to be zero or undefined before backward
// (zero_grad), as the trainer does.
class GradientSync {
 public:
  GradientSync(Distributed& dist, std::vector<at::Tensor> params, int64_t bucket_bytes, bool overlap);
  ~GradientSync();  // removes the hooks
  GradientSync(const GradientSync&) = delete;
  GradientSync& operator=(const GradientSync&) = delete;

  void Arm(const at::Tensor& loss);  // before backward: the hooks collect gradients (no-op without overlap)
  void Finish();  // issue the rest, wait, average, write .grad; throws what a collective threw
  bool overlap() const { return overlap_; }
  size_t num_buckets() const { return buckets_.size(); }
  // Buckets issued from the hooks during the last backward (the rest were issued by Finish); for tests and logs.
  size_t issued_during_backward() const { return issued_in_hooks_; }
  // Seconds from the last Arm() to each bucket's issue (index order); -1 for buckets issued by Finish().
  std::vector<double> issue_offsets_seconds() const;

 private:
  struct Bucket {
    std::vector<size_t> params;  // indices into params_
    at::Tensor flat;             // the packed gradients, reused every step
    size_t missing = 0;          // gradients not yet arrived in this step
    std::unique_ptr<Distributed::Pending> pending;
  };
  void OnGradient(size_t index, const at::Tensor& grad);
  void IssueReadyLocked();  // issues buckets next_.. while complete
  Distributed& dist_;
  std::vector<at::Tensor> params_;
  bool overlap_, active_;
  std::vector<Bucket> buckets_;
  std::vector<size_t> bucket_of_;         // param -> bucket
  std::vector<int64_t> offset_of_;        // param -> offset in its bucket's flat buffer
  std::vector<char> arrived_;             // param -> gradient copied in this step
  std::vector<std::pair<size_t, unsigned>> hooks_;  // (param, hook handle)
  mutable std::mutex mu_;
  bool armed_ = false;
  size_t next_ = 0, issued_in_hooks_ = 0;
  std::chrono::steady_clock::time_point armed_at_;
  std::vector<double> issue_offsets_;
};

// The post-backward sync in one call: GradientSync(dist, params, bucket_bytes, false).Finish().
void AllReduceGradients(Distributed& dist, const std::vector<at::Tensor>& params, int64_t bucket_bytes);

// Copies rank root's values of `tensors` (parameters and buffers) to every rank, in buckets.
void BroadcastTensors(Distributed& dist, const std::vector<at::Tensor>& tensors, int root, int64_t bucket_bytes);

// Hosts a c10d TCPStore server on 0.0.0.0:`port`, as torchrun's elastic agent does for
// TORCHELASTIC_USE_AGENT_STORE=True (the ranks then connect as clients under /worker/attempt_<restart>). For
// tests and tools that launch ranks without torchrun. Throws std::runtime_error when the port is taken.
class StoreServer {
 public:
  StoreServer(int port, double timeout_s);
  ~StoreServer();
  int port() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace train
}  // namespace d3flow
