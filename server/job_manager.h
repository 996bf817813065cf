// JobManager: the bounded job queue, the worker pool that runs jobs through a JobRunner, job states, deadlines,
// cancellation, result TTL, idempotency keys and drain. gRPC-free; the service (service.h) is a thin layer on it.
//
// States: QUEUED -> RUNNING -> SUCCEEDED | FAILED | CANCELLED (QUEUED -> CANCELLED directly on cancel).
// A running job is cancelled by setting its cancel flag, which the runner checks at least once per frame; the job
// becomes CANCELLED (or FAILED with DEADLINE_EXCEEDED after its deadline) when the runner returns. Finished jobs
// and their results are dropped result_ttl_s after they finish. Memory: the encoded frames of queued and running
// jobs are held (<= (queue_capacity + workers) * max_frames_per_job frame messages); a job's frames are released
// when it finishes.
//
// With a JobStore (server/job_store.h, `--state-dir`): every state change (queued, running, final) is written
// through before it is visible, results live only in the store (GetResult reads them back, the same bytes before
// and after a restart), the store is restored at construction, and the size cap (state_max_bytes) evicts the
// oldest finished jobs. Jobs cancelled by a shutdown stay unfinished in the store and run again after a restart.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "common/metrics.h"
#include "server/job_runner.h"
#include "server/options.h"
#include "server/status.h"

namespace d3flow {
namespace server {

enum class JobState { kQueued, kRunning, kSucceeded, kFailed, kCancelled };
const char* ToString(JobState state);  // "queued" | "running" | "succeeded" | "failed" | "cancelled"
inline bool IsFinal(JobState s) { return s == JobState::kSucceeded || s == JobState::kFailed || s == JobState::kCancelled; }

class JobStore;

// A consistent copy of one job's public state.
struct JobSnapshot {
  std::string id, name;
  JobState state = JobState::kQueued;
  slam::Mode mode = slam::Mode::kMono;
  bool has_ground_truth = false;
  int frames_total = 0, frames_processed = 0, keyframes = 0;
  double fps = 0;
  std::string stage;
  std::string error_code, error_message;  // gRPC code name + text, FAILED / CANCELLED only
  double created_unix = 0, started_unix = 0, finished_unix = 0;
  int queue_position = -1;  // QUEUED: 0 = next
  uint64_t version = 0;     // increases on every change (WatchJob)
};

// An upload spooled to disk (durable store), handed to Submit: the store renames it to the job's name and
// `taken` is set; otherwise (idempotent duplicate, error) the caller deletes it.
struct SpooledUpload {
  std::string path;    // committed (fsynced) spool file
  int64_t bytes = 0;
  std::string header;  // serialized d3flow.v1.SubmitHeader: the spec without the frames
  bool taken = false;
};

// The result of a SUCCEEDED job: the outcome in memory (no store) or the serialized d3flow.v1.Result (without
// the job field) as the store holds it.
struct JobResult {
  std::shared_ptr<const JobOutcome> outcome;
  std::shared_ptr<const std::string> encoded;
};

// Reads a stored upload back into a job spec (server: ReplayUpload). Throws on a bad file.
using SpecLoader = std::function<JobSpec(const std::string& upload_path)>;

class JobManager {
 public:
  // runner may be null (no model): Submit then throws UNAVAILABLE. registry: where the d3flow_eval_* series live.
  // store (may be null = in memory only; outlives the manager): every job record and result is written to it as
  // it changes, and the jobs it holds are restored here -- finished ones listed again, queued ones queued, running
  // ones re-queued (options.restart_running = "requeue") or FAILED (UNAVAILABLE, "fail"); spec_loader reads the
  // frames of a restored job back when a worker takes it.
  JobManager(const ServerOptions& options, std::shared_ptr<JobRunner> runner, metrics::Registry* registry,
             JobStore* store = nullptr, SpecLoader spec_loader = {});
  ~JobManager();  // cancels every job and joins the workers
  JobManager(const JobManager&) = delete;
  JobManager& operator=(const JobManager&) = delete;

  // Throws ServiceError UNAVAILABLE (draining, runner not ready) or RESOURCE_EXHAUSTED (queue full). Cheap; the
  // service calls it on the header so a doomed upload fails before its frames are sent.
  void CheckAccepting() const;
  // Returns the job of `idempotency_key` when one is known (not expired), else "".
  std::string FindByIdempotencyKey(const std::string& key) const;
  // Queues a job (ids are assigned here: spec.id is overwritten). With a known idempotency key the existing job's
  // id is returned and nothing is queued (*existing = true). deadline_s: run-time limit (> 0). Throws as
  // CheckAccepting.
  // With a store, `upload` is the spooled upload (required); the record is durable when Submit returns.
  std::string Submit(JobSpec spec, const std::string& idempotency_key, double deadline_s, bool* existing,
                     SpooledUpload* upload = nullptr);
  JobStore* store() const { return store_; }

  // Throws ServiceError NOT_FOUND for unknown (or expired) ids.
  JobSnapshot Get(const std::string& id) const;
  // Requests cancellation; returns the state after the request (final already for a queued job).
  JobSnapshot Cancel(const std::string& id);
  // Newest first; all states when state_filter is null.
  std::vector<JobSnapshot> List(size_t limit, const JobState* state_filter) const;
  // The outcome of a SUCCEEDED job. NOT_FOUND, or FAILED_PRECONDITION naming the state.
  JobResult Result(const std::string& id, JobSnapshot* snapshot) const;
  // Blocks until the job's version exceeds `after_version` or timeout_s passes; returns the current snapshot
  // (and the poses so far when poses != null). NOT_FOUND when the job disappears.
  JobSnapshot WaitForChange(const std::string& id, uint64_t after_version, double timeout_s,
                            eval::Trajectory* poses) const;

  // Drain: refuse new jobs (UNAVAILABLE); queued and running jobs continue.
  void BeginDrain();
  bool draining() const { return draining_.load(); }
  // Waits until no job is queued or running; false on timeout.
  bool WaitIdle(double timeout_s) const;
  // Cancels every queued and running job (reason in error_message) and waits up to timeout_s for the runners.
  // keep_in_store: the store keeps them unfinished (shutdown: the next server runs them again).
  void CancelAll(const std::string& reason, double timeout_s, bool keep_in_store = false);
  int queue_depth() const;
  int running() const;

 private:
  struct Record {
    JobSnapshot snap;
    std::shared_ptr<JobSpec> spec;  // released when the job finishes
    std::shared_ptr<const JobOutcome> outcome;
    eval::Trajectory poses;         // estimate so far
    std::string idempotency_key;
    std::atomic<bool> cancel{false};
    Code cancel_code = Code::kCancelled;  // kDeadlineExceeded when the watchdog cancelled it
    std::string cancel_reason;
    double deadline_s = 0;
    std::chrono::steady_clock::time_point started;
    uint64_t seq = 0;
    bool keep_in_store = false;  // cancelled by a shutdown: the store keeps the job unfinished
    std::string upload_path;     // stored frames while unfinished (store only)
    int64_t upload_bytes = 0, result_bytes = 0;
  };
  void WorkerLoop();
  void JanitorLoop();
  void RunJob(const std::shared_ptr<Record>& rec);
  // mu_ held. persist: write the final state (and `result`, serialized) to the store, delete the upload.
  void Finish(Record* rec, JobState state, const std::string& code, const std::string& message,
              bool persist = true, const std::string* result = nullptr);
  void Restore();                     // constructor, before the workers start
  void EnforceStoreCapLocked();       // mu_ held: evicts the oldest finished jobs above state_max_bytes
  void RemoveLocked(const std::vector<std::string>& ids);  // mu_ held: from memory and store
  void StoreUpdateLocked(const JobSnapshot& snap);          // mu_ held; errors are logged and counted
  void Touch(Record* rec);            // mu_ held: version++, notify, update gauges
  void UpdateGaugesLocked();          // mu_ held
  void CheckAcceptingLocked() const;  // mu_ held

  const ServerOptions options_;
  std::shared_ptr<JobRunner> runner_;
  JobStore* store_ = nullptr;
  SpecLoader spec_loader_;
  mutable std::mutex mu_;
  mutable std::condition_variable changed_;  // any job changed, or the queue did
  std::map<std::string, std::shared_ptr<Record>> jobs_;
  std::map<std::string, std::string> by_key_;  // idempotency key -> id
  std::deque<std::string> queue_;
  uint64_t next_id_ = 1;
  uint64_t version_ = 0;
  int running_ = 0;
  bool stop_ = false;
  std::atomic<bool> draining_{false};
  std::vector<std::thread> workers_;
  std::thread janitor_;

  metrics::Gauge* queue_depth_gauge_;
  metrics::Gauge* fps_gauge_;
  metrics::Histogram* job_seconds_;
  std::map<JobState, metrics::Gauge*> state_gauges_;
  metrics::Gauge* store_bytes_gauge_ = nullptr;
  metrics::Counter* store_errors_ = nullptr;
};

}  // namespace server
}  // namespace d3flow
