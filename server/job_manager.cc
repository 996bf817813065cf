// JobManager: queue, workers, watchdog (deadlines, TTL), states and the d3flow_eval_* job metrics.
#include "server/job_manager.h"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "common/error.h"
#include "common/log.h"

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

std::string ToString(SensorMode mode) {
  switch (mode) {
    case SensorMode::kMono: return "mono";
    case SensorMode::kStereo: return "stereo";
    case SensorMode::kRgbd: return "rgbd";
  }
  return "?";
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

eval::EvalReport EvaluateAgainstGroundTruth(const JobSpec& job, const eval::Trajectory& trajectory) {
  const data::Sequence& seq = job.sequence;
  if (!seq.has_gt_poses()) throw InvalidArgument("job " + job.id + ": no ground-truth poses to evaluate against");
  eval::Trajectory gt;
  gt.has_timestamps = trajectory.has_timestamps;
  for (int i = 0; i < seq.num_frames; ++i) {
    const Eigen::Isometry3d T_cw = data::PoseFromVec7(seq.gt_poses[size_t(i)]);
    gt.timestamps.push_back(seq.timestamps[size_t(i)]);
    gt.poses.push_back(T_cw.inverse().matrix());
  }
  job.eval.Validate(false);
  return eval::EvaluateTrajectories(gt, trajectory, job.eval);
}

void EvaluateOutcome(const JobSpec& job, JobOutcome* out) {
  out->evaluated = false;
  if (!job.sequence.has_gt_poses()) {
    out->evaluation_note = "no ground truth submitted";
    return;
  }
  try {
    out->report = EvaluateAgainstGroundTruth(job, out->trajectory);
    out->evaluated = true;
  } catch (const InvalidArgument& e) {
    out->evaluation_note = std::string("not evaluated: ") + e.what();
  }
}

JobManager::JobManager(const ServerOptions& options, std::shared_ptr<JobRunner> runner,
                       metrics::Registry* registry)
    : options_(options), runner_(std::move(runner)) {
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
  for (int i = 0; i < options_.workers; ++i) workers_.emplace_back([this] { WorkerLoop(); });
  janitor_ = std::thread([this] { JanitorLoop(); });
}

JobManager::~JobManager() {
  CancelAll("server shutting down", 10.0);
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
                               bool* existing) {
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
  char id[32];
  std::snprintf(id, sizeof(id), "job-%06llu", static_cast<unsigned long long>(next_id_++));
  auto rec = std::make_shared<Record>();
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

std::shared_ptr<const JobOutcome> JobManager::Result(const std::string& id, JobSnapshot* snapshot) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = jobs_.find(id);
  if (it == jobs_.end()) throw ServiceError(Code::kNotFound, "job '" + id + "' not found (unknown or expired)");
  *snapshot = it->second->snap;
  if (snapshot->state != JobState::kSucceeded) {
    throw ServiceError(Code::kFailedPrecondition,
                       "job '" + id + "' is " + ToString(snapshot->state) + ", a result exists only when succeeded");
  }
  return it->second->outcome;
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
  if (poses) *poses = rec->poses;
  return rec->snap;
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

void JobManager::CancelAll(const std::string& reason, double timeout_s) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const std::string& id : queue_) Finish(jobs_[id].get(), JobState::kCancelled, "CANCELLED", reason);
    queue_.clear();
    for (auto& kv : jobs_) {
      Record* rec = kv.second.get();
      if (rec->snap.state == JobState::kRunning && !rec->cancel) {
        rec->cancel_code = Code::kCancelled;
        rec->cancel_reason = reason;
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

void JobManager::Finish(Record* rec, JobState state, const std::string& code, const std::string& message) {
  rec->snap.state = state;
  rec->snap.error_code = code;
  rec->snap.error_message = message;
  rec->snap.finished_unix = NowUnix();
  rec->spec.reset();  // frames are no longer needed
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
  {
    std::lock_guard<std::mutex> lock(mu_);
    spec = rec->spec;
  }
  JobState state = JobState::kFailed;
  std::string code, message;
  auto outcome = std::make_shared<JobOutcome>();
  const auto t0 = std::chrono::steady_clock::now();
  try {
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
  } catch (const std::exception& e) {
    code = CodeName(Code::kInternal);
    message = e.what();
  } catch (...) {
    code = CodeName(Code::kInternal);
    message = "unknown exception in the SLAM runner";
  }
  job_seconds_->Observe(SecondsSince(t0));
  std::lock_guard<std::mutex> lock(mu_);
  if (state == JobState::kSucceeded) {
    rec->outcome = outcome;
    rec->snap.frames_processed = rec->snap.frames_total;
    rec->snap.stage = "done";
    rec->poses = outcome->trajectory;
  }
  Finish(rec.get(), state, code, message);
}

void JobManager::JanitorLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stop_) {
    changed_.wait_for(lock, std::chrono::milliseconds(100));
    if (stop_) break;
    const double now = NowUnix();
    bool removed = false;
    for (auto it = jobs_.begin(); it != jobs_.end();) {
      Record* rec = it->second.get();
      if (rec->snap.state == JobState::kRunning && !rec->cancel && SecondsSince(rec->started) > rec->deadline_s) {
        rec->cancel_code = Code::kDeadlineExceeded;
        rec->cancel_reason = "job ran past its deadline of " + std::to_string(rec->deadline_s) + " s";
        rec->cancel = true;
      }
      if (IsFinal(rec->snap.state) && now - rec->snap.finished_unix > options_.result_ttl_s) {
        if (!rec->idempotency_key.empty()) by_key_.erase(rec->idempotency_key);
        it = jobs_.erase(it);
        removed = true;
      } else {
        ++it;
      }
    }
    if (removed) UpdateGaugesLocked();
  }
}

}  // namespace server
}  // namespace d3flow
