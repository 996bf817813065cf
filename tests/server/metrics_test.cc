// /metrics of a real server scraped over HTTP after real calls: the d3flow_eval_* series are there with the right
// values and `promtool check metrics` accepts the exposition; the process_* series follow the process.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <vector>

#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

TEST(MetricsTest, ScrapedSeriesPassPromtool) {
  TestServer ts(LoopbackOptions());
  ASSERT_GT(ts.server->metrics_port(), 0);
  EvaluationClient client(ts.client_options());
  const JobSnapshot job = client.Submit(SynthSequence(5, 64, 48), SubmitSpec{});
  EXPECT_EQ(client.Watch(job.id, false).state, JobState::kSucceeded);
  client.Result(job.id);
  try {
    client.Get("job-missing");
  } catch (const ServiceError&) {
  }
  std::string status;
  const std::string body = HttpGet(ts.server->metrics_port(), "/metrics", &status);
  EXPECT_NE(status.find("200"), std::string::npos) << status;
  for (const char* want : {"d3flow_eval_requests_total{code=\"OK\",method=\"Submit\"} 1",
                           "d3flow_eval_requests_total{code=\"NOT_FOUND\",method=\"GetJob\"} 1",
                           "d3flow_eval_requests_total{code=\"OK\",method=\"GetResult\"} 1",
                           "d3flow_eval_jobs{state=\"succeeded\"} 1", "d3flow_eval_jobs{state=\"running\"} 0",
                           "d3flow_eval_queue_depth 0", "d3flow_eval_job_seconds_count 1", "d3flow_slam_fps",
                           "d3flow_build_info{version=\""}) {
    EXPECT_NE(body.find(want), std::string::npos) << "missing '" << want << "' in\n" << body;
  }
  if (std::string(D3FLOW_PROMTOOL).empty()) GTEST_SKIP() << "promtool not installed";
  const std::string path = ::testing::TempDir() + "/d3flow_server_metrics_" + std::to_string(::getpid()) + ".txt";
  std::ofstream(path) << body;
  const std::string cmd = std::string(D3FLOW_PROMTOOL) + " check metrics < " + path + " > " + path + ".out 2>&1";
  const int rc = std::system(cmd.c_str());
  std::ifstream out(path + ".out");
  const std::string report((std::istreambuf_iterator<char>(out)), std::istreambuf_iterator<char>());
  EXPECT_EQ(rc, 0) << report << "\n" << body;
}

// The standard process_* series (common/process_metrics.h) are read from /proc at each scrape: plausible values,
// and they follow the process (open fds and RSS rise when the process opens files and touches memory).
TEST(MetricsTest, ProcessSeriesFollowTheProcess) {
  TestServer ts(LoopbackOptions());
  const int port = ts.server->metrics_port();
  ASSERT_GT(port, 0);
  const std::string before = HttpGet(port, "/metrics");
  const double now =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  const double start = SeriesValue(before, "process_start_time_seconds");
  EXPECT_GT(start, now - 24 * 3600.0);
  EXPECT_LE(start, now + 1);
  EXPECT_GT(SeriesValue(before, "process_cpu_seconds_total"), 0);
  EXPECT_GT(SeriesValue(before, "process_max_fds"), 0);
  EXPECT_GT(SeriesValue(before, "process_threads"), 1);  // gRPC, workers, exposer
  const double rss0 = SeriesValue(before, "process_resident_memory_bytes");
  const double fds0 = SeriesValue(before, "process_open_fds");
  EXPECT_GT(rss0, 1e6);
  EXPECT_GT(fds0, 2);
  std::vector<int> fds;
  for (int i = 0; i < 20; ++i) fds.push_back(::open("/dev/null", O_RDONLY));
  std::vector<char> block(64u << 20, 1);  // 64 MiB, touched
  const std::string after = HttpGet(port, "/metrics");
  EXPECT_GE(SeriesValue(after, "process_open_fds"), fds0 + 20);
  EXPECT_GT(SeriesValue(after, "process_resident_memory_bytes"), rss0 + 48e6);
  EXPECT_GE(SeriesValue(after, "process_cpu_seconds_total"), SeriesValue(before, "process_cpu_seconds_total"));
  EXPECT_EQ(SeriesValue(after, "process_start_time_seconds"), start);
  for (int fd : fds) ::close(fd);
  EXPECT_EQ(block[12345], 1);
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
