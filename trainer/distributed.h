// Data-parallel collectives behind a small interface, so that all c10d usage (whose headers and API changed
// between LibTorch 1.13 and 2.x) stays in trainer/distributed.cc.
//
// Rendezvous from torchrun's environment (ARCHITECTURE §10): MASTER_ADDR, MASTER_PORT, RANK, WORLD_SIZE,
// LOCAL_RANK. Rank 0 hosts the TCPStore and the other ranks connect as clients -- except with
// TORCHELASTIC_USE_AGENT_STORE=True (torchrun's agent already hosts it), where every rank is a client and keys
// live under PrefixStore("/worker/attempt_<TORCHELASTIC_RESTART_COUNT>"). Backend: NCCL for CUDA tensors,
// Gloo for CPU tensors (each only when this LibTorch build has it; otherwise a clear error).
// Gloo binds to GLOO_SOCKET_IFNAME (an interface) or D3FLOW_GLOO_HOSTNAME (an address) when set, else to the
// address of the host name (loopback as a fallback), as PyTorch does.
// Without WORLD_SIZE (or WORLD_SIZE=1) FromEnv returns a single-process instance whose collectives are no-ops.
#pragma once

#include <memory>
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

  // In-place sum over ranks of every tensor (contiguous, on the device); all are issued, then waited for.
  virtual void AllReduceSum(std::vector<at::Tensor>& tensors) = 0;
  // In-place broadcast of every tensor from `root`.
  virtual void Broadcast(std::vector<at::Tensor>& tensors, int root) = 0;
  // All ranks reach this point (a one-element all-reduce, which both backends implement on any device).
  virtual void Barrier() = 0;

 protected:
  WorldInfo info_;
};

// Averages the gradients of `params` over ranks: gradients are flattened into buckets of about bucket_bytes
// (parameter order, one dtype per bucket), each bucket all-reduced and divided by the world size, and copied
// back. Missing gradients count as zeros (and are created). No-op for world size 1.
void AllReduceGradients(Distributed& dist, const std::vector<at::Tensor>& params, int64_t bucket_bytes);

// Copies rank root's values of `tensors` (parameters and buffers) to every rank, in buckets.
void BroadcastTensors(Distributed& dist, const std::vector<at::Tensor>& tensors, int root, int64_t bucket_bytes);

}  // namespace train
}  // namespace d3flow
