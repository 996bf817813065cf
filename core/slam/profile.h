// Stage timers of the SLAM for `d3flow bench-slam --profile` (issue: where a frame's milliseconds go).
//
// Off by default: a Scope then costs one relaxed atomic load. On, every Scope waits for the CUDA device at entry
// and at exit (torch::cuda::synchronize), so GPU work is charged to the stage that queued it; the synchronisations
// slow the run down, which is why the profiled run is reported beside an unprofiled one. Stages nest: a Scope
// opened inside another is named "outer/inner" (per thread), and the report gives inclusive times.
// While on, a RecordFunction observer also counts, per stage, the tensor ops that went through the dispatcher and
// the host synchronisations among them (a scalar read of a CUDA tensor; a copy between the host and a CUDA device
// from or to unpinned memory): launch and sync overhead is what a small-shape GPU pipeline loses its time to.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace d3flow {
namespace slam {
namespace profile {

// sync_cuda: synchronise the CUDA device at every scope boundary (turn on when the SLAM runs on a GPU).
// memory_device >= 0 (a CUDA build, that device visible): also the peak allocated CUDA bytes of every stage -- the
// caching allocator's peak is reset at every scope boundary and folded into the enclosing scopes, so a stage's peak
// includes its children's. The allocator's peak is per device, not per thread: meaningful for a SLAM that runs its
// stages on one thread (the profiled runs do).
void Enable(bool sync_cuda, int memory_device = -1);
void Disable();
bool Enabled();

struct StageTime {
  std::string stage;  // "track/frontend/update/net"
  double seconds = 0;
  int64_t calls = 0;
  int64_t ops = 0;        // dispatcher ops inside the stage (inclusive), this thread
  int64_t host_syncs = 0; // of them: scalar reads of CUDA tensors and unpinned host<->CUDA copies
  int64_t peak_bytes = 0; // peak CUDA bytes allocated while the stage ran (max over its calls); 0 when not tracked
};
// The stages so far, in order of first use; Reset clears them.
std::vector<StageTime> Snapshot();
void Reset();

// Where the counted host synchronisations come from: per innermost stage, the dispatcher-op chain that made each
// one ("aten::cholesky_solve>aten::item>aten::_local_scalar_dense": the outermost op, the direct parent, the sync
// itself), with its count. Exclusive: a sync is listed under the stage that was innermost when it happened. Sorted
// by stage, then by count (largest first). Reset clears them.
struct SyncSource {
  std::string stage, ops;
  int64_t count = 0;
};
std::vector<SyncSource> SyncSources();

// Tests only: count scalar reads and copies of host tensors as if they were the device's, so that the sync
// accounting can be exercised on a machine without a GPU.
void CountHostAsDeviceForTesting(bool on);

class Scope {
 public:
  explicit Scope(const char* stage);
  ~Scope();
  Scope(const Scope&) = delete;
  Scope& operator=(const Scope&) = delete;

 private:
  bool on_ = false;
  double t0_ = 0;
  size_t depth_ = 0;
  int64_t ops0_ = 0, syncs0_ = 0;
  bool mem_ = false;  // pushed a running peak (memory tracking was on at entry)
};

}  // namespace profile
}  // namespace slam
}  // namespace d3flow

#define D3FLOW_PROFILE_CAT2(a, b) a##b
#define D3FLOW_PROFILE_CAT(a, b) D3FLOW_PROFILE_CAT2(a, b)
// D3FLOW_PROFILE("encode"); -- times the rest of the enclosing block as stage "encode".
#define D3FLOW_PROFILE(stage) ::d3flow::slam::profile::Scope D3FLOW_PROFILE_CAT(d3flow_profile_scope_, __LINE__)(stage)
