// Tests of the Prometheus registry (exposition format, validation, histogram maths) and the HTTP exposer
// (a real socket on a loopback port), with `promtool check metrics` as the independent format checker.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "common/metrics.h"

namespace d3flow {
namespace metrics {
namespace {

std::string HttpGet(int port, const std::string& path) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    ::close(fd);
    return "";
  }
  std::string req = "GET " + path + " HTTP/1.0\r\nHost: localhost\r\n\r\n";
  ::send(fd, req.data(), req.size(), 0);
  std::string resp;
  char buf[4096];
  ssize_t n;
  while ((n = ::recv(fd, buf, sizeof(buf), 0)) > 0) resp.append(buf, static_cast<size_t>(n));
  ::close(fd);
  return resp;
}

void Fill(Registry& r) {
  r.GetCounter("d3flow_eval_requests_total", "RPCs by method and code", {{"method", "Submit"}, {"code", "OK"}})->Inc(3);
  r.GetCounter("d3flow_eval_requests_total", "RPCs by method and code", {{"method", "GetJob"}, {"code", "NOT_FOUND"}})
      ->Inc();
  r.GetGauge("d3flow_train_loss", "Loss terms of the last step", {{"term", "geo \"ph\"\n"}})->Set(0.25);
  auto* h = r.GetHistogram("d3flow_train_step_seconds", "Step wall time", {}, {0.1, 1.0, 10.0});
  for (double v : {0.05, 0.5, 0.7, 5.0, 50.0}) h->Observe(v);
}

TEST(Metrics, RendersExpositionFormat) {
  Registry r;
  Fill(r);
  std::string text = r.Render();
  EXPECT_NE(text.find("# TYPE d3flow_eval_requests_total counter"), std::string::npos);
  EXPECT_NE(text.find("d3flow_eval_requests_total{code=\"OK\",method=\"Submit\"} 3"), std::string::npos) << text;
  EXPECT_NE(text.find("d3flow_train_loss{term=\"geo \\\"ph\\\"\\n\"} 0.25"), std::string::npos) << text;
  // Cumulative buckets: <=0.1: 1, <=1: 3, <=10: 4, +Inf: 5; sum 56.25
  EXPECT_NE(text.find("d3flow_train_step_seconds_bucket{le=\"0.10000000000000001\"} 1"), std::string::npos) << text;
  EXPECT_NE(text.find("d3flow_train_step_seconds_bucket{le=\"1\"} 3"), std::string::npos) << text;
  EXPECT_NE(text.find("d3flow_train_step_seconds_bucket{le=\"10\"} 4"), std::string::npos) << text;
  EXPECT_NE(text.find("d3flow_train_step_seconds_bucket{le=\"+Inf\"} 5"), std::string::npos) << text;
  EXPECT_NE(text.find("d3flow_train_step_seconds_sum 56.25"), std::string::npos) << text;
  EXPECT_NE(text.find("d3flow_train_step_seconds_count 5"), std::string::npos) << text;
}

TEST(Metrics, RejectsBadNamesAndTypeClashes) {
  Registry r;
  EXPECT_THROW(r.GetCounter("1bad", "x"), std::invalid_argument);
  EXPECT_THROW(r.GetGauge("ok_name", "x", {{"bad-label", "v"}}), std::invalid_argument);
  r.GetCounter("d3flow_x_total", "x");
  EXPECT_THROW(r.GetGauge("d3flow_x_total", "x"), std::invalid_argument);
  EXPECT_THROW(r.GetCounter("d3flow_x_total", "x")->Inc(-1), std::invalid_argument);
  EXPECT_THROW(r.GetHistogram("d3flow_h", "x", {{"le", "1"}}), std::invalid_argument);
}

TEST(Metrics, ConcurrentUpdatesAreNotLost) {
  Registry r;
  auto* c = r.GetCounter("d3flow_c_total", "c");
  std::vector<std::thread> ts;
  for (int t = 0; t < 4; ++t)
    ts.emplace_back([c] {
      for (int i = 0; i < 10000; ++i) c->Inc();
    });
  for (auto& t : ts) t.join();
  EXPECT_EQ(c->Value(), 40000.0);
}

TEST(Metrics, ServesOverHttpAndPassesPromtool) {
  Registry r;
  Fill(r);
  MetricsServer server(&r, "127.0.0.1", 0);
  ASSERT_GT(server.port(), 0);
  std::string resp = HttpGet(server.port(), "/metrics");
  ASSERT_EQ(resp.rfind("HTTP/1.0 200 OK", 0), 0u) << resp;
  EXPECT_NE(resp.find("text/plain; version=0.0.4"), std::string::npos);
  std::string body = resp.substr(resp.find("\r\n\r\n") + 4);
  EXPECT_EQ(body, r.Render());
  EXPECT_EQ(HttpGet(server.port(), "/nope").rfind("HTTP/1.0 404", 0), 0u);
  EXPECT_EQ(HttpGet(server.port(), "/healthz").rfind("HTTP/1.0 200", 0), 0u);

  std::string promtool = D3FLOW_PROMTOOL;
  if (promtool.empty()) GTEST_SKIP() << "promtool not installed (scripts/setup.sh installs Debian's prometheus)";
  std::string path = ::testing::TempDir() + "/d3flow_metrics.txt";
  std::ofstream(path) << body;
  std::string cmd = promtool + " check metrics < " + path + " 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[512];
  while (std::fgets(buf, sizeof(buf), p)) out += buf;
  int rc = ::pclose(p);
  EXPECT_EQ(rc, 0) << out;
  EXPECT_EQ(out.find("error"), std::string::npos) << out;
}

TEST(Metrics, BindFailureNamesTheAddress) {
  Registry r;
  MetricsServer a(&r, "127.0.0.1", 0);
  try {
    MetricsServer b(&r, "127.0.0.1", a.port());
    FAIL() << "second bind on the same port succeeded";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(a.port())), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace metrics
}  // namespace d3flow
