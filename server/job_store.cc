// JobStore on SQLite (Debian libsqlite3): schema version 1, WAL journal, synchronous=FULL.
#include "server/job_store.h"

#include <dirent.h>
#include <sqlite3.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <set>

#include "common/error.h"
#include "common/log.h"

namespace d3flow {
namespace server {
namespace {

constexpr int kSchemaVersion = 1;

const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs(
  id TEXT PRIMARY KEY,
  seq INTEGER NOT NULL,
  name TEXT NOT NULL,
  state TEXT NOT NULL,
  mode TEXT NOT NULL,
  has_ground_truth INTEGER NOT NULL,
  frames_total INTEGER NOT NULL,
  frames_processed INTEGER NOT NULL,
  keyframes INTEGER NOT NULL,
  fps REAL NOT NULL,
  stage TEXT NOT NULL,
  error_code TEXT NOT NULL,
  error_message TEXT NOT NULL,
  created_unix REAL NOT NULL,
  started_unix REAL NOT NULL,
  finished_unix REAL NOT NULL,
  idempotency_key TEXT NOT NULL,
  deadline_s REAL NOT NULL,
  header BLOB NOT NULL,
  upload_path TEXT NOT NULL,
  upload_bytes INTEGER NOT NULL,
  result BLOB,
  result_bytes INTEGER NOT NULL DEFAULT 0);
CREATE INDEX IF NOT EXISTS jobs_by_seq ON jobs(seq);
)sql";

JobState ParseState(const std::string& s, const std::string& where) {
  for (JobState st : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded, JobState::kFailed,
                      JobState::kCancelled}) {
    if (s == ToString(st)) return st;
  }
  throw IoError(where, "unknown job state '" + s + "' in the job store");
}

// The stored mode string (written by slam::ToString); anything else reads as mono.
slam::Mode ModeFromStore(const std::string& s) {
  if (s == "stereo") return slam::Mode::kStereo;
  if (s == "rgbd") return slam::Mode::kRgbd;
  return slam::Mode::kMono;
}

// SQLite's message plus the OS error behind it (e.g. "disk I/O error (File too large)").
std::string SqliteError(sqlite3* db) {
  std::string m = sqlite3_errmsg(db);
  const int e = sqlite3_system_errno(db);
  if (e != 0) m += std::string(" (") + std::strerror(e) + ")";
  return m;
}

// One prepared statement; finalized on scope exit.
class Stmt {
 public:
  Stmt(sqlite3* db, const char* sql, const std::string& path) : db_(db), path_(path) {
    if (sqlite3_prepare_v2(db, sql, -1, &s_, nullptr) != SQLITE_OK) Fail("prepare");
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt& Text(int i, const std::string& v) {
    Check(sqlite3_bind_text(s_, i, v.data(), int(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Stmt& Blob(int i, const std::string& v) {
    Check(sqlite3_bind_blob(s_, i, v.data(), int(v.size()), SQLITE_TRANSIENT));
    return *this;
  }
  Stmt& Null(int i) {
    Check(sqlite3_bind_null(s_, i));
    return *this;
  }
  Stmt& Int(int i, int64_t v) {
    Check(sqlite3_bind_int64(s_, i, v));
    return *this;
  }
  Stmt& Real(int i, double v) {
    Check(sqlite3_bind_double(s_, i, v));
    return *this;
  }
  // True while there is a row.
  bool Step() {
    const int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    Fail("step");
  }
  void Run() {
    while (Step()) {
    }
  }
  std::string ColText(int i) const {
    const unsigned char* p = sqlite3_column_text(s_, i);
    return p ? std::string(reinterpret_cast<const char*>(p), size_t(sqlite3_column_bytes(s_, i))) : std::string();
  }
  std::string ColBlob(int i) const {
    const void* p = sqlite3_column_blob(s_, i);
    return p ? std::string(static_cast<const char*>(p), size_t(sqlite3_column_bytes(s_, i))) : std::string();
  }
  int64_t ColInt(int i) const { return sqlite3_column_int64(s_, i); }
  double ColReal(int i) const { return sqlite3_column_double(s_, i); }
  bool ColNull(int i) const { return sqlite3_column_type(s_, i) == SQLITE_NULL; }

 private:
  void Check(int rc) {
    if (rc != SQLITE_OK) Fail("bind");
  }
  [[noreturn]] void Fail(const char* what) {
    throw IoError(path_, std::string("job store ") + what + " failed: " + SqliteError(db_));
  }
  sqlite3* db_;
  sqlite3_stmt* s_ = nullptr;
  std::string path_;
};

void MakeDir(const std::string& path) {
  if (::mkdir(path.c_str(), 0750) != 0 && errno != EEXIST) {
    throw IoError(path, std::string("cannot create the state directory: ") + std::strerror(errno));
  }
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISDIR(st.st_mode)) throw IoError(path, "not a directory");
}

void MakeDirs(const std::string& path) {
  for (size_t at = 1; (at = path.find('/', at)) != std::string::npos; ++at) {
    const std::string parent = path.substr(0, at);
    if (::mkdir(parent.c_str(), 0750) != 0 && errno != EEXIST) {
      throw IoError(parent, std::string("cannot create: ") + std::strerror(errno));
    }
  }
  MakeDir(path);
}

}  // namespace

JobStore::JobStore(std::string dir, sqlite3* db)
    : dir_(std::move(dir)), db_path_(dir_ + "/jobs.db"), uploads_dir_(dir_ + "/uploads"), db_(db) {}

JobStore::~JobStore() {
  if (db_) sqlite3_close_v2(db_);
  if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

void JobStore::Exec(const char* sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
    std::string msg = err ? err : sqlite3_errmsg(db_);
    if (const int e = sqlite3_system_errno(db_)) msg += std::string(" (") + std::strerror(e) + ")";
    sqlite3_free(err);
    throw IoError(db_path_, "job store: " + msg);
  }
}

std::unique_ptr<JobStore> JobStore::Open(const std::string& dir_in) {
  if (dir_in.empty()) throw IoError(dir_in, "empty state directory");
  std::string dir = dir_in;
  while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
  MakeDirs(dir);
  MakeDir(dir + "/uploads");
  // One server per state dir: two would both restore and run the same queued jobs.
  const std::string lock_path = dir + "/serve.lock";
  const int lock_fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0640);
  if (lock_fd < 0) throw IoError(lock_path, std::string("cannot open the state dir lock: ") + std::strerror(errno));
  if (::flock(lock_fd, LOCK_EX | LOCK_NB) != 0) {
    char pid[32] = {0};
    const ssize_t n = ::pread(lock_fd, pid, sizeof(pid) - 1, 0);
    ::close(lock_fd);
    throw IoError(lock_path, "the state directory is in use by another d3flow serve" +
                                 (n > 0 ? std::string(" (pid ") + std::string(pid, size_t(n)) + ")" : std::string()) +
                                 "; give each server its own --state-dir");
  }
  const std::string pid = std::to_string(::getpid());
  if (::ftruncate(lock_fd, 0) != 0 || ::pwrite(lock_fd, pid.data(), pid.size(), 0) < 0) {
    // the pid is informational only
  }
  const std::string path = dir + "/jobs.db";
  sqlite3* db = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                                 nullptr);
  std::unique_ptr<JobStore> store(new JobStore(dir, db));
  store->lock_fd_ = lock_fd;
  if (rc != SQLITE_OK) {
    throw IoError(path, std::string("cannot open the job store: ") + (db ? SqliteError(db) : "out of memory"));
  }
  sqlite3_busy_timeout(db, 5000);
  sqlite3_extended_result_codes(db, 1);
  try {
    // The first read of a damaged file fails here ("file is not a database"); quick_check finds damaged pages.
    {
      Stmt s(db, "PRAGMA quick_check", path);
      std::string problems;
      while (s.Step()) {
        const std::string row = s.ColText(0);
        if (row != "ok" && problems.size() < 500) problems += (problems.empty() ? "" : "; ") + row;
      }
      if (!problems.empty()) throw IoError(path, "job store is corrupt (quick_check: " + problems + ")");
    }
    int64_t version = 0;
    {
      Stmt s(db, "PRAGMA user_version", path);
      if (s.Step()) version = s.ColInt(0);
    }
    bool has_jobs = false;
    {
      Stmt s(db, "SELECT count(*) FROM sqlite_master WHERE type='table' AND name='jobs'", path);
      if (s.Step()) has_jobs = s.ColInt(0) > 0;
    }
    if (has_jobs && version != kSchemaVersion) {
      throw IoError(path, "job store has schema version " + std::to_string(version) + ", this server reads version " +
                              std::to_string(kSchemaVersion));
    }
    if (!has_jobs && version != 0) {
      throw IoError(path, "job store has schema version " + std::to_string(version) + " but no jobs table");
    }
    store->Exec("PRAGMA journal_mode=WAL");
    store->Exec("PRAGMA synchronous=FULL");
    // A write at start: a read-only file or a full disk fails now, with the file named, not at the first job.
    store->Exec("BEGIN IMMEDIATE");
    store->Exec(kSchema);
    store->Exec(("PRAGMA user_version=" + std::to_string(kSchemaVersion)).c_str());
    {
      Stmt s(db, "INSERT INTO meta(key, value) VALUES('last_open_pid', ?1) "
                 "ON CONFLICT(key) DO UPDATE SET value = excluded.value", path);
      s.Text(1, std::to_string(::getpid())).Run();
    }
    store->Exec("COMMIT");
  } catch (const IoError& e) {
    sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
    // SQLite names the problem ("file is not a database", "database disk image is malformed", "disk is full");
    // the message says what to do about it.
    throw IoError(path, std::string(e.what()).substr(path.size() + 2) +
                            " -- refusing to start with an empty job list in its place: fix the cause (disk space, "
                            "permissions) or move the file away (its jobs and results are then lost) or restore it "
                            "from a backup");
  }
  return store;
}

std::vector<StoredJob> JobStore::LoadAll(uint64_t* next_seq) {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<StoredJob> out;
  Stmt s(db_, "SELECT id, seq, name, state, mode, has_ground_truth, frames_total, frames_processed, keyframes, fps, "
              "stage, error_code, error_message, created_unix, started_unix, finished_unix, idempotency_key, "
              "deadline_s, header, upload_path, upload_bytes, result_bytes FROM jobs ORDER BY seq",
         db_path_);
  uint64_t max_seq = 0;
  while (s.Step()) {
    StoredJob j;
    j.snap.id = s.ColText(0);
    j.seq = uint64_t(s.ColInt(1));
    j.snap.name = s.ColText(2);
    j.snap.state = ParseState(s.ColText(3), db_path_);
    j.snap.mode = ModeFromStore(s.ColText(4));
    j.snap.has_ground_truth = s.ColInt(5) != 0;
    j.snap.frames_total = int(s.ColInt(6));
    j.snap.frames_processed = int(s.ColInt(7));
    j.snap.keyframes = int(s.ColInt(8));
    j.snap.fps = s.ColReal(9);
    j.snap.stage = s.ColText(10);
    j.snap.error_code = s.ColText(11);
    j.snap.error_message = s.ColText(12);
    j.snap.created_unix = s.ColReal(13);
    j.snap.started_unix = s.ColReal(14);
    j.snap.finished_unix = s.ColReal(15);
    j.idempotency_key = s.ColText(16);
    j.deadline_s = s.ColReal(17);
    j.header = s.ColBlob(18);
    j.upload_path = s.ColText(19);
    j.upload_bytes = s.ColInt(20);
    j.result_bytes = s.ColInt(21);
    max_seq = std::max(max_seq, j.seq);
    out.push_back(std::move(j));
  }
  uint64_t next = max_seq + 1;
  Stmt m(db_, "SELECT value FROM meta WHERE key = 'next_seq'", db_path_);
  if (m.Step()) next = std::max<uint64_t>(next, std::stoull(m.ColText(0)));
  *next_seq = next;
  return out;
}

int JobStore::RemoveOrphanUploads(const std::vector<std::string>& keep_paths) {
  const std::set<std::string> keep(keep_paths.begin(), keep_paths.end());
  int removed = 0;
  // The uploads folder holds only files this class names.
  const std::string cmd_dir = uploads_dir_;
  if (DIR* d = ::opendir(cmd_dir.c_str())) {
    while (dirent* e = ::readdir(d)) {
      const std::string name = e->d_name;
      if (name == "." || name == "..") continue;
      const std::string path = cmd_dir + "/" + name;
      if (keep.count(path)) continue;
      if (::unlink(path.c_str()) == 0) {
        ++removed;
        D3FLOW_LOG(kInfo) << "job store: removed " << path << " (no unfinished job names it: a cut-off upload)";
      }
    }
    ::closedir(d);
  }
  return removed;
}

std::string JobStore::NewUploadPath() {
  std::lock_guard<std::mutex> lock(mu_);
  return uploads_dir_ + "/tmp-" + std::to_string(::getpid()) + "-" + std::to_string(++spool_counter_) + ".partial";
}

void JobStore::Insert(StoredJob* job, uint64_t next_seq) {
  std::lock_guard<std::mutex> lock(mu_);
  if (!job->upload_path.empty()) {
    const std::string final_path = uploads_dir_ + "/" + job->snap.id + ".upload";
    if (std::rename(job->upload_path.c_str(), final_path.c_str()) != 0) {
      throw IoError(job->upload_path, std::string("cannot rename the spooled upload: ") + std::strerror(errno));
    }
    job->upload_path = final_path;
  }
  const JobSnapshot& s = job->snap;
  try {
    Exec("BEGIN IMMEDIATE");
    Stmt ins(db_, "INSERT INTO jobs(id, seq, name, state, mode, has_ground_truth, frames_total, frames_processed, "
                  "keyframes, fps, stage, error_code, error_message, created_unix, started_unix, finished_unix, "
                  "idempotency_key, deadline_s, header, upload_path, upload_bytes, result, result_bytes) "
                  "VALUES(?1,?2,?3,?4,?5,?6,?7,?8,?9,?10,?11,?12,?13,?14,?15,?16,?17,?18,?19,?20,?21,NULL,0)",
             db_path_);
    ins.Text(1, s.id).Int(2, int64_t(job->seq)).Text(3, s.name).Text(4, ToString(s.state)).Text(5, ToString(s.mode))
        .Int(6, s.has_ground_truth).Int(7, s.frames_total).Int(8, s.frames_processed).Int(9, s.keyframes)
        .Real(10, s.fps).Text(11, s.stage).Text(12, s.error_code).Text(13, s.error_message).Real(14, s.created_unix)
        .Real(15, s.started_unix).Real(16, s.finished_unix).Text(17, job->idempotency_key).Real(18, job->deadline_s)
        .Blob(19, job->header).Text(20, job->upload_path).Int(21, job->upload_bytes);
    ins.Run();
    Stmt meta(db_, "INSERT INTO meta(key, value) VALUES('next_seq', ?1) "
                   "ON CONFLICT(key) DO UPDATE SET value = excluded.value", db_path_);
    meta.Text(1, std::to_string(next_seq)).Run();
    Exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    ::unlink(job->upload_path.c_str());
    throw;
  }
}

void JobStore::Update(const JobSnapshot& s) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt u(db_, "UPDATE jobs SET state=?2, frames_total=?3, frames_processed=?4, keyframes=?5, fps=?6, stage=?7, "
              "error_code=?8, error_message=?9, started_unix=?10, finished_unix=?11 WHERE id=?1", db_path_);
  u.Text(1, s.id).Text(2, ToString(s.state)).Int(3, s.frames_total).Int(4, s.frames_processed).Int(5, s.keyframes)
      .Real(6, s.fps).Text(7, s.stage).Text(8, s.error_code).Text(9, s.error_message).Real(10, s.started_unix)
      .Real(11, s.finished_unix);
  u.Run();
}

void JobStore::Finish(const JobSnapshot& s, const std::string* result) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt u(db_, "UPDATE jobs SET state=?2, frames_total=?3, frames_processed=?4, keyframes=?5, fps=?6, stage=?7, "
              "error_code=?8, error_message=?9, started_unix=?10, finished_unix=?11, upload_path='', "
              "upload_bytes=0, result=?12, result_bytes=?13 WHERE id=?1", db_path_);
  u.Text(1, s.id).Text(2, ToString(s.state)).Int(3, s.frames_total).Int(4, s.frames_processed).Int(5, s.keyframes)
      .Real(6, s.fps).Text(7, s.stage).Text(8, s.error_code).Text(9, s.error_message).Real(10, s.started_unix)
      .Real(11, s.finished_unix);
  if (result) {
    u.Blob(12, *result).Int(13, int64_t(result->size()));
  } else {
    u.Null(12).Int(13, 0);
  }
  u.Run();
}

std::string JobStore::LoadResult(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  Stmt s(db_, "SELECT result FROM jobs WHERE id = ?1", db_path_);
  s.Text(1, id);
  if (!s.Step() || s.ColNull(0)) throw IoError(db_path_, "job store holds no result of job '" + id + "'");
  return s.ColBlob(0);
}

void JobStore::Remove(const std::vector<std::string>& ids) {
  if (ids.empty()) return;
  std::lock_guard<std::mutex> lock(mu_);
  try {
    Exec("BEGIN IMMEDIATE");
    for (const std::string& id : ids) {
      Stmt one(db_, "DELETE FROM jobs WHERE id = ?1", db_path_);
      one.Text(1, id).Run();
    }
    Exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

}  // namespace server
}  // namespace d3flow
