// A real Prometheus server (the Debian package's /usr/bin/prometheus) scrapes a live d3flow server's /metrics on
// 127.0.0.1 and its HTTP query API returns the service's series. Skipped, saying so, when prometheus is absent.
#include <gtest/gtest.h>

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>

#include <fcntl.h>

#include <cctype>
#include <string>
#include <vector>

#include "tests/server/cheap_runner.h"
#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

int FreePort() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  int port = -1;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  ::close(fd);
  return port;
}

std::string UrlEncode(const std::string& s) {
  std::string out;
  char buf[4];
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '_' || c == '-' || c == '.') {
      out += char(c);
    } else {
      std::snprintf(buf, sizeof(buf), "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

// The Prometheus child: started with posix_spawn, stopped (SIGTERM, then SIGKILL) by its pid.
struct Prometheus {
  pid_t pid = -1;
  ~Prometheus() {
    if (pid <= 0) return;
    ::kill(pid, SIGTERM);
    int status = 0;
    if (!WaitFor([&] { return ::waitpid(pid, &status, WNOHANG) == pid; }, 10)) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
    }
  }
};

TEST(PrometheusScrapeTest, RealPrometheusScrapesAndAnswersQueries) {
  const std::string bin = D3FLOW_PROMETHEUS;
  if (bin.empty() || ::access(bin.c_str(), X_OK) != 0) {
    GTEST_SKIP() << "prometheus binary not found (Debian package 'prometheus'): real-scrape test skipped";
  }
  TestServer ts(LoopbackOptions(), std::make_shared<CheapJobRunner>());
  EvaluationClient client(ts.client_options());
  EXPECT_EQ(client.Watch(client.Submit(SynthSequence(4, 64, 48), SubmitSpec{}).id, false).state,
            JobState::kSucceeded);

  const std::string dir = ::testing::TempDir() + "/d3flow_prom_" + std::to_string(::getpid());
  ASSERT_EQ(std::system(("rm -rf " + dir + " && mkdir -p " + dir + "/data").c_str()), 0);
  {
    std::ofstream cfg(dir + "/prometheus.yml");
    cfg << "global:\n  scrape_interval: 1s\n  scrape_timeout: 1s\n"
        << "scrape_configs:\n  - job_name: d3flow-test\n    static_configs:\n"
        << "      - targets: ['127.0.0.1:" << ts.server->metrics_port() << "']\n";
  }
  const int web_port = FreePort();
  ASSERT_GT(web_port, 0);
  const std::string listen = "--web.listen-address=127.0.0.1:" + std::to_string(web_port);
  const std::string config = "--config.file=" + dir + "/prometheus.yml";
  const std::string storage = "--storage.tsdb.path=" + dir + "/data";
  const std::string log = dir + "/prometheus.log";
  std::vector<std::string> args = {bin, config, storage, listen, "--log.level=warn"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(&a[0]);
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  Prometheus prom;
  ASSERT_EQ(posix_spawn(&prom.pid, bin.c_str(), &fa, nullptr, argv.data(), environ), 0);
  posix_spawn_file_actions_destroy(&fa);
  auto prom_log = [&] {
    std::ifstream f(log);
    return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  };

  std::string status;
  ASSERT_TRUE(WaitFor([&] {
    HttpGet(web_port, "/-/ready", &status);
    return status.find("200") != std::string::npos;
  }, 60)) << "prometheus not ready: " << status << "\n" << prom_log();

  // The scrape target is up, and the service's series are queryable.
  const std::string up = "/api/v1/query?query=" + UrlEncode("up{job=\"d3flow-test\"}");
  std::string body;
  EXPECT_TRUE(WaitFor([&] {
    body = HttpGet(web_port, up);
    return body.find("\"value\":[") != std::string::npos && body.find(",\"1\"]") != std::string::npos;
  }, 30)) << body << "\n" << prom_log();
  const std::string q = "/api/v1/query?query=" + UrlEncode("d3flow_eval_requests_total{method=\"Submit\",code=\"OK\"}");
  EXPECT_TRUE(WaitFor([&] {
    body = HttpGet(web_port, q);
    return body.find("\"__name__\":\"d3flow_eval_requests_total\"") != std::string::npos;
  }, 30)) << body << "\n" << prom_log();
  EXPECT_NE(body.find("\"status\":\"success\""), std::string::npos) << body;
  EXPECT_NE(body.find("\"method\":\"Submit\""), std::string::npos) << body;
  EXPECT_NE(body.find("\"job\":\"d3flow-test\""), std::string::npos) << body;
  EXPECT_NE(body.find(",\"1\"]"), std::string::npos) << "one Submit OK expected: " << body;
  // A gauge and a histogram too (the dashboards' queries use them).
  body = HttpGet(web_port, "/api/v1/query?query=" + UrlEncode("d3flow_eval_jobs{state=\"succeeded\"}"));
  EXPECT_NE(body.find(",\"1\"]"), std::string::npos) << body;
  body = HttpGet(web_port, "/api/v1/query?query=" +
                               UrlEncode("histogram_quantile(0.5, rate(d3flow_eval_job_seconds_bucket[1m]))"));
  EXPECT_NE(body.find("\"status\":\"success\""), std::string::npos) << body;
  std::printf("prometheus %s scraped 127.0.0.1:%d; query answered: %s\n", bin.c_str(), ts.server->metrics_port(),
              body.substr(0, 160).c_str());
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
