// Graceful drain on SIGTERM, in a child process running the serve loop: the running job finishes (or is cancelled
// after the grace period), new Submits get UNAVAILABLE meanwhile, the process exits 0 (clean) or 1 (cancelled).
#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <fstream>
#include <thread>
#include <vector>

#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

struct Child {
  pid_t pid = -1;
  std::string target;
};

Child StartServe(const std::string& port_file, double grace_s) {
  std::remove(port_file.c_str());
  Child c;
  c.pid = ::fork();
  if (c.pid == 0) {
    const std::string grace = std::to_string(grace_s);
    ::execl(D3FLOW_TEST_SERVE_BIN, D3FLOW_TEST_SERVE_BIN, port_file.c_str(), grace.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  WaitFor([&] {
    std::ifstream f(port_file);
    return static_cast<bool>(f >> c.target);
  }, 30);
  return c;
}

// Waits (bounded) for the child; returns its exit status or -1.
int WaitExit(pid_t pid, double timeout_s) {
  int status = 0;
  const bool done = WaitFor([&] { return ::waitpid(pid, &status, WNOHANG) == pid; }, timeout_s);
  if (!done) {
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
    return -1;
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : -2;
}

ClientOptions Options(const std::string& target) {
  ClientOptions c;
  c.target = target;
  c.timeout_s = 60;
  return c;
}

TEST(DrainTest, RunningJobFinishesNewJobsUnavailable) {
  const std::string port_file = ::testing::TempDir() + "/d3flow_drain_port_" + std::to_string(::getpid());
  Child c = StartServe(port_file, 30.0);
  ASSERT_FALSE(c.target.empty()) << "child did not start";
  ASSERT_EQ(c.target.rfind("127.0.0.1:", 0), 0u);
  EvaluationClient client(Options(c.target));
  SubmitSpec slow;
  slow.options["throttle_ms"] = "100";
  const data::Sequence seq = SynthSequence(30, 64, 48);
  const JobSnapshot job = client.Submit(seq, slow);
  ASSERT_TRUE(WaitFor([&] { return client.Get(job.id).state == JobState::kRunning; }, 20));
  JobSnapshot final_job;
  std::thread watcher([&] {
    try {
      final_job = client.Watch(job.id, false);
    } catch (const std::exception& e) {
      ADD_FAILURE() << e.what();
    }
  });
  ASSERT_EQ(::kill(c.pid, SIGTERM), 0);
  // While the job drains (~3 s left): new uploads are refused, health says NOT_SERVING.
  const bool refused = WaitFor([&] {
    try {
      client.Submit(seq, slow);
      return false;
    } catch (const ServiceError& e) {
      return e.code() == Code::kUnavailable;
    }
  }, 10);
  EXPECT_TRUE(refused);
  try {
    EXPECT_EQ(client.Health(), "NOT_SERVING");
  } catch (const ServiceError& e) {
    ADD_FAILURE() << "health during drain: " << e.what();
  }
  watcher.join();
  EXPECT_EQ(final_job.state, JobState::kSucceeded) << final_job.error_message;
  EXPECT_EQ(final_job.frames_processed, 30);
  EXPECT_EQ(WaitExit(c.pid, 60), 0);
}

// Several clients at once: one job running, the others queued, each with a watcher; SIGTERM drains them all
// (queued jobs still run), new uploads get UNAVAILABLE, the process exits 0.
TEST(DrainTest, ConcurrentClientsQueuedJobsFinish) {
  const std::string port_file = ::testing::TempDir() + "/d3flow_drain_port3_" + std::to_string(::getpid());
  Child c = StartServe(port_file, 60.0);
  ASSERT_FALSE(c.target.empty()) << "child did not start";
  constexpr int kJobs = 4;  // = the default --max-uploads: all upload at once
  SubmitSpec slow;
  slow.options["throttle_ms"] = "80";  // ~0.7 s per job: jobs are still queued when the last upload is in
  const data::Sequence seq = SynthSequence(8, 64, 48);
  std::vector<JobSnapshot> finals(kJobs);
  std::vector<std::thread> clients;
  std::atomic<int> submitted{0};
  for (int i = 0; i < kJobs; ++i) {
    clients.emplace_back([&, i] {
      try {
        EvaluationClient client(Options(c.target));
        const JobSnapshot job = client.Submit(seq, slow);
        ++submitted;
        finals[size_t(i)] = client.Watch(job.id, false);
      } catch (const std::exception& e) {
        ADD_FAILURE() << "client " << i << ": " << e.what();
        ++submitted;
      }
    });
  }
  EvaluationClient probe(Options(c.target));
  ASSERT_TRUE(WaitFor([&] { return submitted.load() == kJobs; }, 30));
  int queued = 0;
  for (const JobSnapshot& j : probe.List()) queued += j.state == JobState::kQueued;
  EXPECT_GE(queued, 1) << "the drain should find queued jobs";
  ASSERT_EQ(::kill(c.pid, SIGTERM), 0);
  const bool refused = WaitFor([&] {
    try {
      probe.Submit(seq, slow);
      return false;
    } catch (const ServiceError& e) {
      return e.code() == Code::kUnavailable;
    }
  }, 10);
  EXPECT_TRUE(refused);
  for (auto& t : clients) t.join();
  for (int i = 0; i < kJobs; ++i) {
    EXPECT_EQ(finals[size_t(i)].state, JobState::kSucceeded) << "job " << i << ": " << finals[size_t(i)].error_message;
  }
  EXPECT_EQ(WaitExit(c.pid, 60), 0);
}

TEST(DrainTest, GracePeriodOverCancelsJobs) {
  const std::string port_file = ::testing::TempDir() + "/d3flow_drain_port2_" + std::to_string(::getpid());
  Child c = StartServe(port_file, 0.5);
  ASSERT_FALSE(c.target.empty()) << "child did not start";
  EvaluationClient client(Options(c.target));
  SubmitSpec slow;
  slow.options["throttle_ms"] = "200";
  const JobSnapshot job = client.Submit(SynthSequence(100, 64, 48), slow);
  ASSERT_TRUE(WaitFor([&] { return client.Get(job.id).state == JobState::kRunning; }, 20));
  JobSnapshot last;
  std::thread watcher([&] {
    try {
      last = client.Watch(job.id, false);
    } catch (const std::exception&) {
    }
  });
  ASSERT_EQ(::kill(c.pid, SIGTERM), 0);
  watcher.join();
  EXPECT_EQ(last.state, JobState::kCancelled);
  EXPECT_NE(last.error_message.find("grace period"), std::string::npos) << last.error_message;
  EXPECT_EQ(WaitExit(c.pid, 60), 1);
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
