// Durable job store with real processes: a test server (serve_main.cc, cheap runner, --state-dir) is killed with
// SIGKILL after success, while jobs are queued and running, and in the middle of an upload, then restarted on the
// same state dir; also a SIGTERM whose grace period runs out, a corrupt and a damaged store file, a full disk
// (RLIMIT_FSIZE), TTL expiry across a restart and the size cap. 127.0.0.1 only.
#include <gtest/gtest.h>

#include <dirent.h>
#include <sys/stat.h>

#include <fstream>
#include <set>
#include <thread>

#include "server/image_codec.h"
#include "server/job_store.h"
#include "tests/server/cheap_runner.h"
#include "tests/server/child_server.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

const std::string kBin = D3FLOW_TEST_SERVE_BIN;

std::vector<std::string> Flags(const std::string& state, std::vector<std::string> extra = {}) {
  std::vector<std::string> f{"--state-dir", state, "--runner", "cheap"};
  f.insert(f.end(), extra.begin(), extra.end());
  return f;
}

ClientOptions Opts(const std::string& target) {
  ClientOptions c;
  c.target = target;
  c.timeout_s = 60;
  return c;
}

grpc::Status RawResult(const std::string& target, const std::string& id, v1::Result* out) {
  auto stub = RawStub(target);
  grpc::ClientContext ctx;
  SetDeadline(&ctx);
  v1::GetResultRequest req;
  req.set_id(id);
  return stub->GetResult(&ctx, req, out);
}

std::map<std::string, v1::Job> RawList(const std::string& target) {
  auto stub = RawStub(target);
  grpc::ClientContext ctx;
  SetDeadline(&ctx);
  v1::ListJobsRequest req;
  req.set_page_size(1000);
  v1::ListJobsResponse resp;
  const grpc::Status st = stub->ListJobs(&ctx, req, &resp);
  EXPECT_TRUE(st.ok()) << st.error_message();
  std::map<std::string, v1::Job> out;
  for (const v1::Job& j : resp.jobs()) out[j.id()] = j;
  return out;
}

std::vector<std::string> Files(const std::string& dir) {
  std::vector<std::string> out;
  if (DIR* d = ::opendir(dir.c_str())) {
    while (dirent* e = ::readdir(d)) {
      if (e->d_name[0] != '.') out.push_back(e->d_name);
    }
    ::closedir(d);
  }
  return out;
}

SubmitSpec Keyed(const std::string& key, int throttle_ms = 0) {
  SubmitSpec s;
  s.idempotency_key = key;
  if (throttle_ms > 0) s.options["throttle_ms"] = std::to_string(throttle_ms);
  return s;
}

double NowUnix() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

TEST(RestartTest, FinishedJobsSurviveKill9WithIdenticalResults) {
  const std::string dir = ScratchDir("restart_done"), state = dir + "/state";
  ChildServer c = StartChild(kBin, dir, Flags(state));
  ASSERT_FALSE(c.target.empty()) << c.Log();
  const data::Sequence seq = SynthSequence(8, 64, 48);
  std::string ok_id, failed_id;
  v1::Result before;
  {
    EvaluationClient client(Opts(c.target));
    ok_id = client.Submit(seq, Keyed("key-ok")).id;
    ASSERT_EQ(client.Watch(ok_id, false).state, JobState::kSucceeded);
    SubmitSpec bad = Keyed("key-bad");
    bad.options["no_such_option"] = "1";  // the runner rejects it: FAILED, INVALID_ARGUMENT
    failed_id = client.Submit(seq, bad).id;
    ASSERT_EQ(client.Watch(failed_id, false).state, JobState::kFailed);
    ASSERT_TRUE(RawResult(c.target, ok_id, &before).ok());
  }
  ASSERT_EQ(before.trajectory_size(), 8);
  ASSERT_TRUE(before.evaluated());
  ASSERT_GT(before.metrics_size(), 0);
  ASSERT_FALSE(before.report_markdown().empty());
  const auto listed_before = RawList(c.target);
  Kill9(&c);

  ChildServer c2 = StartChild(kBin, dir, Flags(state));
  ASSERT_FALSE(c2.target.empty()) << c2.Log();
  const auto listed_after = RawList(c2.target);
  ASSERT_EQ(listed_after.size(), 2u);
  for (const auto& kv : listed_before) {
    ASSERT_TRUE(listed_after.count(kv.first)) << kv.first;
    EXPECT_EQ(listed_after.at(kv.first).SerializeAsString(), kv.second.SerializeAsString())
        << kv.second.DebugString() << "\nvs\n" << listed_after.at(kv.first).DebugString();
  }
  EXPECT_EQ(listed_after.at(failed_id).error_code(), "INVALID_ARGUMENT");
  v1::Result after;
  ASSERT_TRUE(RawResult(c2.target, ok_id, &after).ok());
  EXPECT_EQ(after.SerializeAsString(), before.SerializeAsString()) << after.DebugString();

  EvaluationClient client(Opts(c2.target));
  // The final WatchJob update of a restored job carries its whole trajectory.
  eval::Trajectory watched;
  client.Watch(ok_id, true, [&](const JobSnapshot&, const eval::Trajectory& t) { watched = t; });
  EXPECT_EQ(watched.size(), 8u);
  // Idempotency keys still deduplicate; new jobs get new ids.
  EXPECT_EQ(client.Submit(seq, Keyed("key-ok")).id, ok_id);
  const std::string fresh = client.Submit(seq, Keyed("key-new")).id;
  EXPECT_GT(fresh, std::max(ok_id, failed_id));
  EXPECT_EQ(client.Watch(fresh, false).state, JobState::kSucceeded);
  EXPECT_EQ(RawList(c2.target).size(), 3u);
  ASSERT_EQ(::kill(c2.pid, SIGTERM), 0);
  EXPECT_EQ(WaitChild(&c2, 30), 0);
  EXPECT_TRUE(Files(state + "/uploads").empty());  // finished jobs keep no upload
}

// workers = 1: A runs (slowly), B waits. kill -9, restart: A runs again from its stored upload, B runs.
void QueuedAndRunning(const std::string& name, const std::string& restart_running) {
  const std::string dir = ScratchDir(name), state = dir + "/state";
  const std::vector<std::string> flags = Flags(state, {"--workers", "1", "--restart-running", restart_running});
  ChildServer c = StartChild(kBin, dir, flags);
  ASSERT_FALSE(c.target.empty()) << c.Log();
  const data::Sequence slow_seq = SynthSequence(12, 64, 48, 1, 3), quick_seq = SynthSequence(6, 64, 48, 1, 4);
  std::string a, b;
  {
    EvaluationClient client(Opts(c.target));
    a = client.Submit(slow_seq, Keyed("A", 150)).id;
    b = client.Submit(quick_seq, Keyed("B")).id;
    ASSERT_TRUE(WaitFor([&] { return client.Get(a).frames_processed >= 2; }, 20));
    ASSERT_EQ(client.Get(b).state, JobState::kQueued);
  }
  EXPECT_EQ(Files(state + "/uploads").size(), 2u);  // both uploads kept until the jobs finish
  const double killed = NowUnix();
  Kill9(&c);

  ChildServer c2 = StartChild(kBin, dir, flags);
  ASSERT_FALSE(c2.target.empty()) << c2.Log();
  EvaluationClient client(Opts(c2.target));
  const JobSnapshot fa = client.Watch(a, false), fb = client.Watch(b, false);
  EXPECT_EQ(fb.state, JobState::kSucceeded) << fb.error_message;
  EXPECT_EQ(client.Result(b).trajectory.size(), 6u);
  if (restart_running == "requeue") {
    EXPECT_EQ(fa.state, JobState::kSucceeded) << fa.error_message;
    EXPECT_GT(fa.started_unix, killed);  // it ran again, after the restart
    EXPECT_EQ(fa.frames_processed, 12);
    const ClientResult ra = client.Result(a);
    EXPECT_EQ(ra.trajectory.size(), 12u);
    EXPECT_TRUE(ra.evaluated);
  } else {
    EXPECT_EQ(fa.state, JobState::kFailed);
    EXPECT_EQ(fa.error_code, "UNAVAILABLE");
    EXPECT_NE(fa.error_message.find("restarted while the job was running"), std::string::npos) << fa.error_message;
  }
  EXPECT_EQ(client.Submit(slow_seq, Keyed("A", 150)).id, a);  // the key still names the job
  EXPECT_EQ(RawList(c2.target).size(), 2u);
  EXPECT_TRUE(Files(state + "/uploads").empty());
  ASSERT_EQ(::kill(c2.pid, SIGTERM), 0);
  EXPECT_EQ(WaitChild(&c2, 30), 0);
}

TEST(RestartTest, QueuedAndRunningJobsRunAfterKill9) { QueuedAndRunning("restart_requeue", "requeue"); }
TEST(RestartTest, RunningJobFailsAfterKill9WhenAskedTo) { QueuedAndRunning("restart_fail", "fail"); }

TEST(RestartTest, CutOffUploadIsNotRegistered) {
  const std::string dir = ScratchDir("restart_cut"), state = dir + "/state";
  ChildServer c = StartChild(kBin, dir, Flags(state));
  ASSERT_FALSE(c.target.empty()) << c.Log();
  auto stub = RawStub(c.target);
  grpc::ClientContext ctx;
  SetDeadline(&ctx);
  v1::Job job;
  auto w = stub->Submit(&ctx, &job);
  v1::SubmitRequest h = Header(20, "cut");
  h.mutable_header()->set_idempotency_key("cut-key");
  ASSERT_TRUE(w->Write(h));
  const std::string png = EncodePngRgb(data::ImageU8(64, 48, 3, 90));
  for (int i = 0; i < 5; ++i) {
    v1::SubmitRequest f;
    f.mutable_frame()->set_index(i);
    f.mutable_frame()->set_left(png);
    ASSERT_TRUE(w->Write(f));
  }
  // The server spools what arrived; kill it mid-stream.
  ASSERT_TRUE(WaitFor([&] {
    for (const std::string& f : Files(state + "/uploads")) {
      if (f.find(".partial") != std::string::npos) return true;
    }
    return false;
  }, 10));
  Kill9(&c);
  w->WritesDone();
  EXPECT_FALSE(w->Finish().ok());

  ChildServer c2 = StartChild(kBin, dir, Flags(state));
  ASSERT_FALSE(c2.target.empty()) << c2.Log();
  EXPECT_TRUE(RawList(c2.target).empty());
  EXPECT_TRUE(Files(state + "/uploads").empty());  // the partial file was removed at start
  EXPECT_NE(c2.Log().find("cut-off upload"), std::string::npos) << c2.Log();
  // The key of the cut-off upload names no job: a complete upload with it is a new job.
  EvaluationClient client(Opts(c2.target));
  const JobSnapshot j = client.Submit(SynthSequence(4, 64, 48), Keyed("cut-key"));
  EXPECT_EQ(j.id, "job-000001");
  EXPECT_EQ(client.Watch(j.id, false).state, JobState::kSucceeded);
  Kill9(&c2);
}

// SIGTERM whose grace period runs out: the cancelled jobs stay in the store and run after the restart.
TEST(RestartTest, JobsCancelledByShutdownRunAfterRestart) {
  const std::string dir = ScratchDir("restart_term"), state = dir + "/state";
  const std::vector<std::string> flags = Flags(state, {"--workers", "1"});
  ChildServer c = StartChild(kBin, dir, flags, /*grace_s=*/0.3);
  ASSERT_FALSE(c.target.empty()) << c.Log();
  std::string a, b;
  {
    EvaluationClient client(Opts(c.target));
    a = client.Submit(SynthSequence(10, 64, 48, 1, 5), Keyed("A", 100)).id;
    b = client.Submit(SynthSequence(4, 64, 48, 1, 6), Keyed("B")).id;
    ASSERT_TRUE(WaitFor([&] { return client.Get(a).state == JobState::kRunning; }, 20));
  }
  ASSERT_EQ(::kill(c.pid, SIGTERM), 0);
  EXPECT_EQ(WaitChild(&c, 30), 1);  // jobs had to be cancelled
  ChildServer c2 = StartChild(kBin, dir, flags);
  ASSERT_FALSE(c2.target.empty()) << c2.Log();
  EvaluationClient client(Opts(c2.target));
  EXPECT_EQ(client.Watch(a, false).state, JobState::kSucceeded);
  EXPECT_EQ(client.Watch(b, false).state, JobState::kSucceeded);
  Kill9(&c2);
}

TEST(RestartTest, CorruptStoreFailsAtStartNamingTheFile) {
  const std::string dir = ScratchDir("restart_corrupt"), state = dir + "/state";
  ASSERT_EQ(::mkdir(state.c_str(), 0750), 0);
  const std::string db = state + "/jobs.db";
  std::string garbage;
  for (int i = 0; i < 200; ++i) garbage += "this is not a database, it is a text file. ";
  {
    std::ofstream f(db, std::ios::binary);
    f << garbage;
  }
  ChildServer c = StartChild(kBin, dir, Flags(state));
  EXPECT_TRUE(c.target.empty()) << "started on a corrupt store";
  const std::string log = c.Log();
  EXPECT_NE(log.find(db), std::string::npos) << log;
  EXPECT_NE(log.find("not a database"), std::string::npos) << log;
  EXPECT_NE(log.find("refusing to start"), std::string::npos) << log;
  Kill9(&c);
  std::ifstream f(db, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  EXPECT_EQ(s.str(), garbage);  // left as it was
}

TEST(RestartTest, DamagedStorePagesFailAtStart) {
  const std::string dir = ScratchDir("restart_damaged"), state = dir + "/state";
  ChildServer c = StartChild(kBin, dir, Flags(state));
  ASSERT_FALSE(c.target.empty()) << c.Log();
  {
    EvaluationClient client(Opts(c.target));
    for (int i = 0; i < 3; ++i) {
      const std::string id = client.Submit(SynthSequence(30, 64, 48, 1, uint64_t(10 + i)), Keyed("d" + std::to_string(i))).id;
      ASSERT_EQ(client.Watch(id, false).state, JobState::kSucceeded);
    }
  }
  ASSERT_EQ(::kill(c.pid, SIGTERM), 0);
  ASSERT_EQ(WaitChild(&c, 30), 0);  // clean close: the WAL is checkpointed into jobs.db
  const std::string db = state + "/jobs.db";
  struct stat st {};
  ASSERT_EQ(::stat(db.c_str(), &st), 0);
  ASSERT_GE(st.st_size, 3 * 4096);
  {
    // Overwrite every page but the first (the header) with a pattern: the pages the tables live on are damaged.
    std::fstream f(db, std::ios::in | std::ios::out | std::ios::binary);
    const std::string junk(size_t(st.st_size) - 4096, '\x5a');
    f.seekp(4096);
    f.write(junk.data(), std::streamsize(junk.size()));
  }
  ChildServer c2 = StartChild(kBin, dir, Flags(state));
  EXPECT_TRUE(c2.target.empty()) << "started on a damaged store";
  const std::string log = c2.Log();
  EXPECT_NE(log.find(db), std::string::npos) << log;
  EXPECT_NE(log.find("refusing to start"), std::string::npos) << log;
  Kill9(&c2);
}

TEST(RestartTest, FullDiskGivesClearErrors) {
  const std::string dir = ScratchDir("restart_full"), state = dir + "/state";
  // At start: not even the database fits.
  ChildServer c = StartChild(kBin, dir, Flags(state), 5, /*file_size_limit=*/8192);  // the log fits
  EXPECT_TRUE(c.target.empty());
  EXPECT_NE(c.Log().find(state + "/jobs.db"), std::string::npos) << c.Log();
  EXPECT_NE(c.Log().find("File too large"), std::string::npos) << c.Log();
  Kill9(&c);
  // Running: the database fits, a large upload does not -> RESOURCE_EXHAUSTED naming the spool file; the server
  // keeps serving and small jobs still run.
  ChildServer c2 = StartChild(kBin, dir, Flags(state), 5, /*file_size_limit=*/1 << 20);
  ASSERT_FALSE(c2.target.empty()) << c2.Log();
  EvaluationClient client(Opts(c2.target));
  try {
    client.Submit(SynthSequence(40, 256, 192), Keyed("big"));
    ADD_FAILURE() << "a 40-frame 256x192 upload fit in 1 MiB";
  } catch (const ServiceError& e) {
    EXPECT_EQ(e.code(), Code::kResourceExhausted) << e.what();
    EXPECT_NE(std::string(e.what()).find(state + "/uploads/"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(Files(state + "/uploads").empty());
  const JobSnapshot j = client.Submit(SynthSequence(3, 64, 48), Keyed("small"));
  EXPECT_EQ(client.Watch(j.id, false).state, JobState::kSucceeded);
  EXPECT_EQ(RawList(c2.target).size(), 1u);
  Kill9(&c2);
}

TEST(RestartTest, SecondServerOnTheSameStateDirIsRefused) {
  const std::string dir = ScratchDir("restart_lock"), state = dir + "/state";
  ChildServer c = StartChild(kBin, dir, Flags(state));
  ASSERT_FALSE(c.target.empty()) << c.Log();
  ChildServer c2 = StartChild(kBin, dir, Flags(state));
  EXPECT_TRUE(c2.target.empty());
  EXPECT_NE(c2.Log().find("in use by another d3flow serve (pid " + std::to_string(c.pid) + ")"), std::string::npos)
      << c2.Log();
  Kill9(&c2);
  Kill9(&c);
  // The lock dies with the process: a restart after kill -9 is not refused.
  ChildServer c3 = StartChild(kBin, dir, Flags(state));
  EXPECT_FALSE(c3.target.empty()) << c3.Log();
  Kill9(&c3);
}

// In-process: TTL expiry removes jobs from the store too, also across a restart; the size cap evicts the oldest.
ServerOptions StoreOptions(const std::string& state) {
  ServerOptions o = LoopbackOptions();
  o.state_dir = state;
  return o;
}

// Rows in the store, read with the sqlite3 shell (the server holds the store's lock meanwhile).
size_t StoredRows(const std::string& state) {
  const std::string cmd = "sqlite3 -readonly '" + state + "/jobs.db' 'SELECT count(*) FROM jobs'";
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return size_t(-1);
  long n = -1;
  if (std::fscanf(p, "%ld", &n) != 1) n = -1;
  ::pclose(p);
  return size_t(n);
}

TEST(StoreTest, ExpiredJobsLeaveTheStore) {
  const std::string state = ScratchDir("store_ttl") + "/state";
  std::string first;
  {
    ServerOptions o = StoreOptions(state);
    o.result_ttl_s = 3600;
    TestServer ts(o, std::make_shared<CheapJobRunner>());
    EvaluationClient client(ts.client_options());
    first = client.Submit(SynthSequence(3, 64, 48), Keyed("ttl-1")).id;
    ASSERT_EQ(client.Watch(first, false).state, JobState::kSucceeded);
  }
  EXPECT_EQ(StoredRows(state), 1u);
  std::this_thread::sleep_for(std::chrono::milliseconds(1200));
  {
    ServerOptions o = StoreOptions(state);
    o.result_ttl_s = 1;  // the stored job is past it: dropped at start
    TestServer ts(o, std::make_shared<CheapJobRunner>());
    EvaluationClient client(ts.client_options());
    EXPECT_THROW(client.Get(first), ServiceError);
    EXPECT_EQ(StoredRows(state), 0u);
    // ... and while running: the janitor drops it from memory and store; its key is free again.
    const std::string second = client.Submit(SynthSequence(3, 64, 48), Keyed("ttl-1")).id;
    EXPECT_NE(second, first);
    ASSERT_EQ(client.Watch(second, false).state, JobState::kSucceeded);
    EXPECT_EQ(StoredRows(state), 1u);
    EXPECT_TRUE(WaitFor([&] { return StoredRows(state) == 0; }, 10));
    EXPECT_THROW(client.Get(second), ServiceError);
  }
}

TEST(StoreTest, SizeCapEvictsTheOldestFinishedJobs) {
  const std::string state = ScratchDir("store_cap") + "/state";
  const data::Sequence seq = SynthSequence(10, 64, 48);
  double one = 0;
  std::string first;
  {
    TestServer ts(StoreOptions(state), std::make_shared<CheapJobRunner>());
    EvaluationClient client(ts.client_options());
    first = client.Submit(seq, Keyed("cap-0")).id;
    ASSERT_EQ(client.Watch(first, false).state, JobState::kSucceeded);
    one = ScrapeValue(ts.server->metrics_port(), "d3flow_eval_store_bytes");
  }
  ASSERT_GT(one, 100);
  ServerOptions o = StoreOptions(state);
  o.state_max_bytes = 2.5 * one;  // two results fit, three do not
  TestServer ts(o, std::make_shared<CheapJobRunner>());
  EvaluationClient client(ts.client_options());
  std::vector<std::string> ids{first};
  for (int i = 1; i <= 3; ++i) {
    ids.push_back(client.Submit(seq, Keyed("cap-" + std::to_string(i))).id);
    ASSERT_EQ(client.Watch(ids.back(), false).state, JobState::kSucceeded);
    EXPECT_LE(ScrapeValue(ts.server->metrics_port(), "d3flow_eval_store_bytes"), o.state_max_bytes);
  }
  EXPECT_THROW(client.Get(ids[0]), ServiceError);
  EXPECT_THROW(client.Get(ids[1]), ServiceError);
  EXPECT_EQ(client.Result(ids[2]).trajectory.size(), 10u);
  EXPECT_EQ(client.Result(ids[3]).trajectory.size(), 10u);
  EXPECT_EQ(StoredRows(state), 2u);
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
