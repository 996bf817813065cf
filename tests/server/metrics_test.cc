// /metrics of a real server scraped over HTTP after real calls: the d3flow_eval_* series are there with the right
// values and `promtool check metrics` accepts the exposition.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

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

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
