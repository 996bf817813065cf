// JobStore: the durable job store of `d3flow serve --state-dir DIR` -- one SQLite database (DIR/jobs.db, WAL,
// synchronous=FULL) holding every job record (header = the spec without frames, state, timestamps, progress at
// the last state change, error) and the result of each succeeded job (a serialized d3flow.v1.Result: trajectory,
// metrics, report, point cloud), plus DIR/uploads/ holding the frames of every job that is not finished yet (so a
// job queued or running when the server died runs again after a restart). gRPC-free and proto-free.
//
// Crash safety: an upload is spooled to uploads/tmp-*.partial, fsynced, renamed to uploads/<id>.upload and only
// then inserted (one transaction with the id counter); at Open, every upload file that no unfinished job names
// (a cut-off upload, a rename whose insert never committed, a finished job's leftover) is deleted. Every write is
// one transaction; SQLite's journal makes a kill -9 at any point leave the last committed state.
// Errors: IoError naming DIR/jobs.db (not a database, corrupt, wrong schema version, disk full, read-only).
// One server per state dir (flock on DIR/serve.lock; a second one fails at Open naming the holder's pid).
// Thread-safe (one connection behind a mutex).
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "server/job_manager.h"  // JobSnapshot, JobState

struct sqlite3;

namespace d3flow {
namespace server {

struct StoredJob {
  JobSnapshot snap;
  uint64_t seq = 0;             // numeric part of the id (order of submission)
  std::string idempotency_key;
  double deadline_s = 0;
  std::string header;           // serialized d3flow.v1.SubmitHeader (the spec without the frames)
  std::string upload_path;      // the frames while the job is not finished, else ""
  int64_t upload_bytes = 0;
  int64_t result_bytes = 0;     // size of the stored result (SUCCEEDED)
};

class JobStore {
 public:
  // Creates DIR (and DIR/uploads) when missing, opens or creates DIR/jobs.db, checks it (quick_check, schema
  // version) and that it is writable. Throws IoError naming the file: never an empty state in place of a
  // damaged one.
  static std::unique_ptr<JobStore> Open(const std::string& dir);
  ~JobStore();
  JobStore(const JobStore&) = delete;
  JobStore& operator=(const JobStore&) = delete;

  const std::string& dir() const { return dir_; }
  const std::string& db_path() const { return db_path_; }

  // Every job record (no results), in submission order; *next_seq: the id counter.
  std::vector<StoredJob> LoadAll(uint64_t* next_seq);
  // Deletes every file in uploads/ not in keep_paths (the uploads of unfinished jobs); returns how many.
  int RemoveOrphanUploads(const std::vector<std::string>& keep_paths);

  // A fresh name for spooling an upload (uploads/tmp-<pid>-<n>.partial).
  std::string NewUploadPath();
  // Renames job.upload_path (a spooled, fsynced upload) to uploads/<id>.upload (job.upload_path is updated), then
  // inserts the record and next_seq in one transaction. Throws IoError (disk full: "database or disk is full").
  void Insert(StoredJob* job, uint64_t next_seq);
  // State, timestamps, progress and error of the job (not its result).
  void Update(const JobSnapshot& snap);
  // The final state plus the result (SUCCEEDED; may be null) in one transaction; the record no longer names an
  // upload. The caller deletes the upload file afterwards.
  void Finish(const JobSnapshot& snap, const std::string* result);
  // The serialized result; throws IoError when the job has none.
  std::string LoadResult(const std::string& id);
  void Remove(const std::vector<std::string>& ids);

 private:
  JobStore(std::string dir, sqlite3* db);
  void Exec(const char* sql);
  std::string dir_, db_path_, uploads_dir_;
  std::mutex mu_;
  sqlite3* db_ = nullptr;
  uint64_t spool_counter_ = 0;
  int lock_fd_ = -1;  // flock on DIR/serve.lock: one server per state dir
};

}  // namespace server
}  // namespace d3flow
