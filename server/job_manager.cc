// JobManager: queue, workers, watchdog (deadlines, TTL), states and the d3flow_eval_* job metrics.
#include "server/job_manager.h"

#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <new>

#include "common/error.h"
#include "common/log.h"
#include "server/convert.h"
#include "server/job_store.h"

namespace d3flow {
namespace server {
namespace {

double NowUnix() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

double SecondsSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

const char* CodeName(Code code) {
  switch (code) {
    case Code::kOk: return "OK";
    case Code::kCancelled: return "CANCELLED";
    case Code::kInvalidArgument: return "INVALID_ARGUMENT";
    case Code::kDeadlineExceeded: return "DEADLINE_EXCEEDED";
    case Code::kNotFound: return "NOT_FOUND";
    case Code::kFailedPrecondition: return "FAILED_PRECONDITION";
    case Code::kOutOfRange: return "OUT_OF_RANGE";
    case Code::kResourceExhausted: return "RESOURCE_EXHAUSTED";
    case Code::kUnavailable: return "UNAVAILABLE";
    case Code::kUnauthenticated: return "UNAUTHENTICATED";
    case Code::kInternal: return "INTERNAL";
  }
  return "UNKNOWN";
}

const char* ToString(JobState state) {
  switch (state) {
    case JobState::kQueued: return "queued";
    case JobState::kRunning: return "running";
    case JobState::kSucceeded: return "succeeded";
    case JobState::kFailed: return "failed";
    case JobState::kCancelled: return "cancelled";
  }
  return "?";
}

void EvaluateOutcome(const JobSpec& job, JobOutcome* out) {
  out->evaluated = false;
  const data::Sequence& seq = job.sequence;
  if (!seq.has_gt_poses()) {
    out->evaluation_note = "no ground truth submitted";
    return;
  }
  eval::Trajectory gt = eval::TrajectoryFromPosesCw(seq.gt_poses, seq.timestamps);
  gt.has_timestamps = out->trajectory.has_timestamps;
  eval::EstimateEvaluation e = eval::EvaluateEstimate(gt, out->trajectory, job.eval);
  if (!e.evaluated) {
    out->evaluation_note = e.note;
    return;
  }
  out->evaluated = true;
  out->report = std::move(e.report);
}

JobManager::JobManager(const ServerOptions& options, std::shared_ptr<JobRunner> runner,
                       metrics::Registry* registry, JobStore* store, SpecLoader spec_loader)
    : options_(options), runner_(std::move(runner)), store_(store), spec_loader_(std::move(spec_loader)) {
  options_.Validate();
  queue_depth_gauge_ = registry->GetGauge("d3flow_eval_queue_depth", "Jobs waiting for a worker");
  fps_gauge_ = registry->GetGauge("d3flow_slam_fps", "Frames per second of the most recent SLAM progress report");
  job_seconds_ = registry->GetHistogram("d3flow_eval_job_seconds", "Run time of finished jobs (queue excluded)", {},
                                        {0.5, 1, 2, 5, 10, 20, 30, 60, 120, 300, 600, 1200, 1800, 3600});
  for (JobState s : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded, JobState::kFailed,
                     JobState::kCancelled}) {
    state_gauges_[s] = registry->GetGauge("d3flow_eval_jobs", "Jobs held by the server, by state",
                                          {{"state", ToString(s)}});
  }
  store_bytes_gauge_ = registry->GetGauge("d3flow_eval_store_bytes",
                                          "Bytes the job store accounts for: results of finished jobs + uploads of "
                                          "unfinished ones (capped by --state-max-bytes)");
  store_errors_ = registry->GetCounter("d3flow_eval_store_errors_total",
                                       "Job store writes that failed (the job lives on in memory only)");
  if (store_) Restore();
  for (int i = 0; i < options_.workers; ++i) workers_.emplace_back([this] { WorkerLoop(); });
  janitor_ = std::thread([this] { JanitorLoop(); });
}

JobManager::~JobManager() {
  CancelAll("server shutting down", 10.0, store_ != nullptr);
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  changed_.notify_all();
  for (auto& t : workers_) t.join();
  janitor_.join();
}

void JobManager::CheckAcceptingLocked() const {
  if (draining_) throw ServiceError(Code::kUnavailable, "server is draining (shutting down); retry elsewhere");
  std::string why;
  if (!runner_) throw ServiceError(Code::kUnavailable, "no SLAM runner in this server (no model loaded)");
  if (!runner_->Ready(&why)) throw ServiceError(Code::kUnavailable, "SLAM runner not ready: " + why);
  if (int(queue_.size()) >= options_.queue_capacity) {
    throw ServiceError(Code::kResourceExhausted, "job queue full (" + std::to_string(queue_.size()) + " of " +
                                                     std::to_string(options_.queue_capacity) + " waiting)");
  }
}

void JobManager::CheckAccepting() const {
  std::lock_guard<std::mutex> lock(mu_);
  CheckAcceptingLocked();
}

std::string JobManager::FindByIdempotencyKey(const std::string& key) const {
  if (key.empty()) return "";
  std::lock_guard<std::mutex> lock(mu_);
  auto it = by_key_.find(key);
  return it == by_key_.end() ? "" : it->second;
}

std::string JobManager::Submit(JobSpec spec, const std::string& idempotency_key, double deadline_s,
                               bool* existing, SpooledUpload* upload) {
  std::lock_guard<std::mutex> lock(mu_);
  *existing = false;
  if (!idempotency_key.empty()) {
    auto it = by_key_.find(idempotency_key);
    if (it != by_key_.end()) {
      *existing = true;
      return it->second;
    }
  }
  CheckAcceptingLocked();
  if (store_ && !upload) throw ServiceError(Code::kInternal, "durable store without a spooled upload");
  char id[32];
  const uint64_t seq = next_id_;
  std::snprintf(id, sizeof(id), "job-%06llu", static_cast<unsigned long long>(seq));
  auto rec = std::make_shared<Record>();
  rec->seq = seq;
  spec.id = id;
  rec->snap.id = id;
  rec->snap.name = spec.sequence.name;
  rec->snap.mode = spec.mode;
  rec->snap.has_ground_truth = spec.sequence.has_gt_poses();
  rec->snap.frames_total = spec.sequence.num_frames;
  rec->snap.created_unix = NowUnix();
  rec->snap.state = JobState::kQueued;
  rec->idempotency_key = idempotency_key;
  rec->deadline_s = deadline_s;
  rec->spec = std::make_shared<JobSpec>(std::move(spec));
  if (store_) {
    StoredJob sj;
    sj.snap = rec->snap;
    sj.seq = seq;
    sj.idempotency_key = idempotency_key;
    sj.deadline_s = deadline_s;
    sj.header = upload->header;
    sj.upload_path = upload->path;
    sj.upload_bytes = upload->bytes;
    try {
      store_->Insert(&sj, seq + 1);  // renames the spool file; on failure it is deleted
      upload->taken = true;
    } catch (const std::exception& e) {
      upload->taken = true;  // Insert removed it
      store_errors_->Inc();
      D3FLOW_LOG(kError) << "job store: cannot record a new job: " << e.what();
      const std::string what = e.what();
      const bool full = what.find("full") != std::string::npos;
      throw ServiceError(full ? Code::kResourceExhausted : Code::kUnavailable,
                         std::string("job store cannot record the job: ") + e.what());
    }
    rec->upload_path = sj.upload_path;
    rec->upload_bytes = sj.upload_bytes;
  }
  next_id_ = seq + 1;
  jobs_[id] = rec;
  if (!idempotency_key.empty()) by_key_[idempotency_key] = id;
  queue_.push_back(id);
  D3FLOW_LOG(kInfo) << "job " << id << " queued: " << rec->snap.name << " (" << rec->snap.frames_total
                    << " frames, " << ToString(rec->snap.mode) << ")";
  Touch(rec.get());
  return id;
}

void JobManager::Touch(Record* rec) {
  rec->snap.version = ++version_;
  UpdateGaugesLocked();
  changed_.notify_all();
}

void JobManager::UpdateGaugesLocked() {
  std::map<JobState, int> counts;
  for (auto& kv : jobs_) counts[kv.second->snap.state]++;
  for (auto& kv : state_gauges_) kv.second->Set(counts[kv.first]);
  queue_depth_gauge_->Set(double(queue_.size()));
  if (store_) {
    int64_t bytes = 0;
    for (auto& kv : jobs_) bytes += kv.second->result_bytes + kv.second->upload_bytes;
    store_bytes_gauge_->Set(double(bytes));
  }
}

JobSnapshot JobManager::Get(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = jobs_.find(id);
  if (it == jobs_.end()) throw ServiceError(Code::kNotFound, "job '" + id + "' not found (unknown or expired)");
  JobSnapshot s = it->second->snap;
  if (s.state == JobState::kQueued) {
    s.queue_position = int(std::find(queue_.begin(), queue_.end(), id) - queue_.begin());
  }
  return s;
}

JobSnapshot JobManager::Cancel(const std::string& id) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = jobs_.find(id);
    if (it == jobs_.end()) throw ServiceError(Code::kNotFound, "job '" + id + "' not found (unknown or expired)");
    Record* rec = it->second.get();
    if (rec->snap.state == JobState::kQueued) {
      queue_.erase(std::remove(queue_.begin(), queue_.end(), id), queue_.end());
      Finish(rec, JobState::kCancelled, "CANCELLED", "cancelled by CancelJob while queued");
    } else if (rec->snap.state == JobState::kRunning && !rec->cancel) {
      rec->cancel_code = Code::kCancelled;
      rec->cancel_reason = "cancelled by CancelJob";
      rec->cancel = true;
    }
  }
  return Get(id);
}

std::vector<JobSnapshot> JobManager::List(size_t limit, const JobState* state_filter) const {
  std::vector<JobSnapshot> out;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto& kv : jobs_) {
      if (state_filter && kv.second->snap.state != *state_filter) continue;
      out.push_back(kv.second->snap);
    }
  }
  // Ids are zero-padded counters: newest = largest.
  std::sort(out.begin(), out.end(), [](const JobSnapshot& a, const JobSnapshot& b) { return a.id > b.id; });
  if (out.size() > limit) out.resize(limit);
  return out;
}

JobResult JobManager::Result(const std::string& id, JobSnapshot* snapshot) const {
  JobResult r;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = jobs_.find(id);
    if (it == jobs_.end()) throw ServiceError(Code::kNotFound, "job '" + id + "' not found (unknown or expired)");
    *snapshot = it->second->snap;
    if (snapshot->state != JobState::kSucceeded) {
      throw ServiceError(Code::kFailedPrecondition,
                         "job '" + id + "' is " + ToString(snapshot->state) + ", a result exists only when succeeded");
    }
    r.outcome = it->second->outcome;
  }
  if (r.outcome) return r;
  if (!store_) throw ServiceError(Code::kInternal, "job '" + id + "' succeeded but holds no result");
  // With a store the result lives there (one copy; the same bytes before and after a restart).
  try {
    r.encoded = std::make_shared<const std::string>(store_->LoadResult(id));
  } catch (const std::exception& e) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!jobs_.count(id)) throw ServiceError(Code::kNotFound, "job '" + id + "' not found (expired or evicted)");
    }
    throw ServiceError(Code::kInternal, std::string("cannot read the result from the job store: ") + e.what());
  }
  return r;
}

JobSnapshot JobManager::WaitForChange(const std::string& id, uint64_t after_version, double timeout_s,
                                      eval::Trajectory* poses) const {
  std::unique_lock<std::mutex> lock(mu_);
  const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  std::shared_ptr<Record> rec;
  for (;;) {
    auto it = jobs_.find(id);
    if (it == jobs_.end()) throw ServiceError(Code::kNotFound, "job '" + id + "' not found (unknown or expired)");
    rec = it->second;
    if (rec->snap.version > after_version || stop_) break;
    if (changed_.wait_until(lock, until) == std::cv_status::timeout) break;
  }
  const JobSnapshot snap = rec->snap;
  if (poses) *poses = rec->poses;
  lock.unlock();
  // A finished job's poses live in the store's result (not in memory): decode them for the final update.
  if (poses && store_ && snap.state == JobState::kSucceeded && poses->size() == 0 && snap.frames_total > 0) {
    try {
      v1::Result stored;
      if (stored.ParseFromString(store_->LoadResult(id))) {
        poses->has_timestamps = true;
        for (int k = 0; k < stored.trajectory_size(); ++k) {
          poses->timestamps.push_back(stored.trajectory(k).timestamp());
          poses->poses.push_back(FromProtoPose(stored.trajectory(k), "stored pose"));
        }
      }
    } catch (const std::exception& e) {
      D3FLOW_LOG(kWarning) << "job " << id << ": poses not read from the job store: " << e.what();
    }
  }
  return snap;
}

void JobManager::BeginDrain() {
  draining_ = true;
  D3FLOW_LOG(kInfo) << "draining: new jobs are refused (UNAVAILABLE)";
}

bool JobManager::WaitIdle(double timeout_s) const {
  std::unique_lock<std::mutex> lock(mu_);
  return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s),
                           [this] { return queue_.empty() && running_ == 0; });
}

void JobManager::CancelAll(const std::string& reason, double timeout_s, bool keep_in_store) {
  const std::string why = keep_in_store && store_ ? reason + " (the job store keeps the job: it runs again when the "
                                                             "server restarts)"
                                                  : reason;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const std::string& id : queue_) {
      Finish(jobs_[id].get(), JobState::kCancelled, "CANCELLED", why, !keep_in_store);
    }
    queue_.clear();
    for (auto& kv : jobs_) {
      Record* rec = kv.second.get();
      if (rec->snap.state == JobState::kRunning && !rec->cancel) {
        rec->cancel_code = Code::kCancelled;
        rec->cancel_reason = why;
        rec->keep_in_store = keep_in_store;
        rec->cancel = true;
      }
    }
    UpdateGaugesLocked();
  }
  changed_.notify_all();
  WaitIdle(timeout_s);
}

int JobManager::queue_depth() const {
  std::lock_guard<std::mutex> lock(mu_);
  return int(queue_.size());
}

int JobManager::running() const {
  std::lock_guard<std::mutex> lock(mu_);
  return running_;
}

void JobManager::Finish(Record* rec, JobState state, const std::string& code, const std::string& message,
                        bool persist, const std::string* result) {
  rec->snap.state = state;
  rec->snap.error_code = code;
  rec->snap.error_message = message;
  rec->snap.finished_unix = NowUnix();
  rec->spec.reset();  // frames are no longer needed
  if (store_ && persist) {
    try {
      store_->Finish(rec->snap, state == JobState::kSucceeded ? result : nullptr);
      if (!rec->upload_path.empty()) ::unlink(rec->upload_path.c_str());
      rec->upload_path.clear();
      rec->upload_bytes = 0;
      if (result && state == JobState::kSucceeded) {
        rec->result_bytes = int64_t(result->size());
        rec->outcome.reset();          // one copy: the store's (GetResult reads it)
        rec->poses = eval::Trajectory();  // WatchJob decodes them from the store
      }
    } catch (const std::exception& e) {
      store_errors_->Inc();
      D3FLOW_LOG(kError) << "job store: job " << rec->snap.id << " finished but not recorded (kept in memory): "
                         << e.what();
    }
  }
  D3FLOW_LOG(kInfo) << "job " << rec->snap.id << " " << ToString(state) << (code.empty() ? "" : " (" + code + ")")
                    << (message.empty() ? "" : ": " + message);
  Touch(rec);
}

void JobManager::WorkerLoop() {
  for (;;) {
    std::shared_ptr<Record> rec;
    {
      std::unique_lock<std::mutex> lock(mu_);
      changed_.wait(lock, [this] { return stop_ || !queue_.empty(); });
      if (stop_) return;
      rec = jobs_[queue_.front()];
      queue_.pop_front();
      rec->snap.state = JobState::kRunning;
      rec->snap.started_unix = NowUnix();
      rec->snap.stage = "starting";
      rec->started = std::chrono::steady_clock::now();
      ++running_;
      StoreUpdateLocked(rec->snap);
      Touch(rec.get());
    }
    RunJob(rec);
    {
      std::lock_guard<std::mutex> lock(mu_);
      --running_;
      UpdateGaugesLocked();
    }
    changed_.notify_all();
  }
}

// Every exception ends here: nothing thrown by a runner crosses the worker thread boundary.
void JobManager::RunJob(const std::shared_ptr<Record>& rec) {
  std::shared_ptr<JobSpec> spec;
  std::string upload_path, id;
  {
    std::lock_guard<std::mutex> lock(mu_);
    spec = rec->spec;
    upload_path = rec->upload_path;
    id = rec->snap.id;
  }
  JobState state = JobState::kFailed;
  std::string code, message;
  auto outcome = std::make_shared<JobOutcome>();
  const auto t0 = std::chrono::steady_clock::now();
  try {
    if (!spec) {  // restored from the store: read the frames back
      if (!spec_loader_ || upload_path.empty()) throw ServiceError(Code::kInternal, "the job's frames are gone");
      try {
        spec = std::make_shared<JobSpec>(spec_loader_(upload_path));
      } catch (const std::exception& e) {
        throw ServiceError(Code::kInternal, std::string("cannot read the stored upload back: ") + e.what());
      }
      spec->id = id;
      D3FLOW_LOG(kInfo) << "job " << id << ": frames read back from " << upload_path;
    }
    ProgressFn progress = [this, rec](const JobProgress& p) {
      std::lock_guard<std::mutex> lock(mu_);
      rec->snap.frames_processed = p.frames_processed;
      rec->snap.frames_total = p.frames_total > 0 ? p.frames_total : rec->snap.frames_total;
      rec->snap.keyframes = p.keyframes;
      rec->snap.fps = p.fps;
      rec->snap.stage = p.stage;
      rec->poses = p.poses;
      fps_gauge_->Set(p.fps);
      Touch(rec.get());
    };
    *outcome = runner_->Run(*spec, progress, rec->cancel);
    if (outcome->run_seconds <= 0) outcome->run_seconds = SecondsSince(t0);
    state = JobState::kSucceeded;
  } catch (const JobCancelled&) {
    std::lock_guard<std::mutex> lock(mu_);
    state = rec->cancel_code == Code::kDeadlineExceeded ? JobState::kFailed : JobState::kCancelled;
    code = CodeName(rec->cancel_code);
    message = rec->cancel_reason.empty() ? "cancelled" : rec->cancel_reason;
  } catch (const InvalidArgument& e) {
    code = CodeName(Code::kInvalidArgument);
    message = e.what();
  } catch (const ServiceError& e) {
    code = CodeName(e.code());
    message = e.what();
  } catch (const std::bad_alloc& e) {  // any runner: out of host memory fails this job only
    code = CodeName(Code::kResourceExhausted);
    message = OutOfMemoryError(id, "the host", "", std::string("std::bad_alloc: ") + e.what()).what();
  } catch (const std::exception& e) {
    code = CodeName(Code::kInternal);
    message = e.what();
  } catch (...) {
    code = CodeName(Code::kInternal);
    message = "unknown exception in the SLAM runner";
  }
  job_seconds_->Observe(SecondsSince(t0));
  std::string encoded;
  if (store_ && state == JobState::kSucceeded) {
    v1::Result r;
    ToProto(*outcome, &r);
    encoded = r.SerializeAsString();
  }
  std::lock_guard<std::mutex> lock(mu_);
  if (state == JobState::kSucceeded) {
    rec->outcome = outcome;
    rec->snap.frames_processed = rec->snap.frames_total;
    rec->snap.stage = "done";
    rec->poses = outcome->trajectory;
  }
  const bool persist = state == JobState::kSucceeded || !rec->keep_in_store;
  Finish(rec.get(), state, code, message, persist, store_ ? &encoded : nullptr);
  EnforceStoreCapLocked();
}

void JobManager::JanitorLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stop_) {
    changed_.wait_for(lock, std::chrono::milliseconds(100));
    if (stop_) break;
    const double now = NowUnix();
    std::vector<std::string> expired;
    for (auto& kv : jobs_) {
      Record* rec = kv.second.get();
      if (rec->snap.state == JobState::kRunning && !rec->cancel && SecondsSince(rec->started) > rec->deadline_s) {
        rec->cancel_code = Code::kDeadlineExceeded;
        rec->cancel_reason = "job ran past its deadline of " + std::to_string(rec->deadline_s) + " s";
        rec->cancel = true;
      }
      if (IsFinal(rec->snap.state) && now - rec->snap.finished_unix > options_.result_ttl_s) {
        expired.push_back(kv.first);
      }
    }
    if (!expired.empty()) {
      RemoveLocked(expired);
      UpdateGaugesLocked();
    }
  }
}

void JobManager::StoreUpdateLocked(const JobSnapshot& snap) {
  if (!store_) return;
  try {
    store_->Update(snap);
  } catch (const std::exception& e) {
    store_errors_->Inc();
    D3FLOW_LOG(kError) << "job store: job " << snap.id << ": state not recorded: " << e.what();
  }
}

void JobManager::RemoveLocked(const std::vector<std::string>& ids) {
  for (const std::string& id : ids) {
    auto it = jobs_.find(id);
    if (it == jobs_.end()) continue;
    if (!it->second->idempotency_key.empty()) by_key_.erase(it->second->idempotency_key);
    if (!it->second->upload_path.empty()) ::unlink(it->second->upload_path.c_str());
    jobs_.erase(it);
  }
  if (!store_) return;
  try {
    store_->Remove(ids);
  } catch (const std::exception& e) {
    store_errors_->Inc();
    D3FLOW_LOG(kError) << "job store: expired jobs not removed (they come back after a restart until the next "
                          "expiry pass): " << e.what();
  }
}

void JobManager::EnforceStoreCapLocked() {
  if (!store_) return;
  int64_t total = 0;
  std::vector<std::pair<double, std::string>> finished;  // (finished_unix, id)
  for (auto& kv : jobs_) {
    total += kv.second->result_bytes + kv.second->upload_bytes;
    if (IsFinal(kv.second->snap.state)) finished.emplace_back(kv.second->snap.finished_unix, kv.first);
  }
  if (double(total) <= options_.state_max_bytes) return;
  std::sort(finished.begin(), finished.end());
  std::vector<std::string> evict;
  for (const auto& f : finished) {
    if (double(total) <= options_.state_max_bytes) break;
    const Record* rec = jobs_[f.second].get();
    total -= rec->result_bytes + rec->upload_bytes;
    evict.push_back(f.second);
  }
  if (evict.empty()) return;
  D3FLOW_LOG(kInfo) << "job store: over state_max_bytes (" << options_.state_max_bytes << "): evicting "
                    << evict.size() << " oldest finished job(s), first " << evict.front();
  RemoveLocked(evict);
  UpdateGaugesLocked();
}

void JobManager::Restore() {
  std::lock_guard<std::mutex> lock(mu_);
  uint64_t next_seq = 1;
  std::vector<StoredJob> stored = store_->LoadAll(&next_seq);  // throws IoError naming the file
  next_id_ = std::max<uint64_t>(next_id_, next_seq);
  const double now = NowUnix();
  std::vector<std::string> expired;
  std::vector<std::string> keep_uploads;
  int n_final = 0, n_queued = 0, n_requeued = 0, n_failed = 0;
  for (StoredJob& j : stored) {
    if (IsFinal(j.snap.state) && now - j.snap.finished_unix > options_.result_ttl_s) {
      expired.push_back(j.snap.id);
      continue;
    }
    auto rec = std::make_shared<Record>();
    rec->snap = j.snap;
    rec->seq = j.seq;
    rec->idempotency_key = j.idempotency_key;
    rec->deadline_s = j.deadline_s > 0 ? j.deadline_s : options_.default_job_deadline_s;
    rec->upload_path = j.upload_path;
    rec->upload_bytes = j.upload_bytes;
    rec->result_bytes = j.result_bytes;
    rec->snap.version = ++version_;
    jobs_[j.snap.id] = rec;
    if (!rec->idempotency_key.empty()) by_key_[rec->idempotency_key] = j.snap.id;
    if (IsFinal(j.snap.state)) {
      ++n_final;
      continue;
    }
    struct stat st {};
    const bool has_upload = !rec->upload_path.empty() && ::stat(rec->upload_path.c_str(), &st) == 0;
    const bool was_running = j.snap.state == JobState::kRunning;
    if (!has_upload) {
      Finish(rec.get(), JobState::kFailed, CodeName(Code::kInternal),
             "the job's stored upload " + rec->upload_path + " is missing after a server restart");
      ++n_failed;
    } else if (was_running && options_.restart_running == "fail") {
      Finish(rec.get(), JobState::kFailed, CodeName(Code::kUnavailable),
             "the server restarted while the job was running (restart_running = fail); submit it again");
      ++n_failed;
    } else {
      if (was_running) {
        D3FLOW_LOG(kInfo) << "job " << j.snap.id << " was running when the server stopped: queued again";
        ++n_requeued;
      } else {
        ++n_queued;
      }
      rec->snap.state = JobState::kQueued;
      rec->snap.started_unix = 0;
      rec->snap.frames_processed = 0;
      rec->snap.keyframes = 0;
      rec->snap.fps = 0;
      rec->snap.stage = "";
      if (was_running) StoreUpdateLocked(rec->snap);
      queue_.push_back(j.snap.id);  // stored in submission order
      keep_uploads.push_back(rec->upload_path);
    }
  }
  if (!expired.empty()) store_->Remove(expired);
  const int orphans = store_->RemoveOrphanUploads(keep_uploads);
  D3FLOW_LOG(kInfo) << "job store " << store_->db_path() << ": " << jobs_.size() << " job(s) restored (" << n_final
                    << " finished, " << n_queued << " queued, " << n_requeued << " re-queued after running, "
                    << n_failed << " failed), " << expired.size() << " expired, " << orphans
                    << " cut-off upload(s) removed; next id " << next_id_;
  EnforceStoreCapLocked();
  UpdateGaugesLocked();
}

}  // namespace server
}  // namespace d3flow
