// Soak on loopback: several clients submit many small jobs (each with its own idempotency key) to a test server
// process with a durable store; in the middle the server is killed with SIGKILL and restarted on the same state
// dir and port. Clients retry every failed call with the same key. At the end: every key names exactly one job,
// every job SUCCEEDED with a full trajectory, ListJobs holds exactly those jobs (zero lost, zero duplicated).
// process_resident_memory_bytes is sampled from /metrics (RSS after warm-up vs. the end is printed; with
// D3FLOW_SOAK_RSS_GROWTH_MAX set, e.g. 0.25, growth above it fails the test).
// Env: D3FLOW_SOAK_SECONDS (default 25: the CI version; tests/server/soak.sh runs >= 600), D3FLOW_SOAK_CLIENTS
// (default 4), D3FLOW_SOAK_RESTARTS (default 1, spread evenly).
#include <gtest/gtest.h>

#include <atomic>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "tests/server/child_server.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

double EnvOr(const char* name, double def) {
  const char* v = std::getenv(name);
  return v && *v ? std::atof(v) : def;
}

int MetricsPort(const ChildServer& c) {
  // serve prints "d3flow serve: listening on host:port (metrics port N)".
  const std::string log = c.Log();
  const std::string key = "(metrics port ";
  const auto at = log.rfind(key);
  return at == std::string::npos ? -1 : std::atoi(log.c_str() + at + key.size());
}

TEST(SoakTest, ManyJobsSeveralClientsRestartInTheMiddle) {
  const double seconds = EnvOr("D3FLOW_SOAK_SECONDS", 25);
  const int clients = int(EnvOr("D3FLOW_SOAK_CLIENTS", 4));
  const int restarts = int(EnvOr("D3FLOW_SOAK_RESTARTS", 1));
  const double rss_growth_max = EnvOr("D3FLOW_SOAK_RSS_GROWTH_MAX", 0);
  const std::string dir = ScratchDir("soak"), state = dir + "/state";
  const int port = FreeLoopbackPort();
  ASSERT_GT(port, 0);
  const std::string target = "127.0.0.1:" + std::to_string(port);
  // Queue and uploads sized for the clients; a long TTL so nothing expires during the run.
  const std::vector<std::string> flags{"--state-dir", state, "--runner", "cheap", "--address", target,
                                       "--workers", "2", "--queue", "64", "--uploads", "16", "--ttl", "86400"};
  ChildServer server = StartChild(D3FLOW_TEST_SERVE_BIN, dir, flags);
  ASSERT_EQ(server.target, target) << server.Log();

  std::atomic<bool> stop{false};
  std::mutex mu;
  std::map<std::string, std::string> key_to_id;  // every key a client got an id for
  std::map<std::string, std::set<std::string>> ids_seen_for_key;
  std::atomic<int> retries{0}, submitted{0};
  std::vector<std::string> errors;
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };

  std::vector<std::thread> threads;
  for (int c = 0; c < clients; ++c) {
    threads.emplace_back([&, c] {
      ClientOptions o;
      o.target = target;
      o.timeout_s = 30;
      EvaluationClient client(o);
      for (int n = 0; !stop; ++n) {
        const std::string key = "soak-" + std::to_string(c) + "-" + std::to_string(n);
        const data::Sequence seq = SynthSequence(3 + (n % 4), 64, 48, 0, uint64_t(c * 1000 + n));
        SubmitSpec spec;
        spec.idempotency_key = key;
        // Retry with the same key until the job is final: whatever the kill cut off is either known (same id) or
        // not recorded (a new, single job).
        for (int attempt = 0;; ++attempt) {
          if (attempt > 200) {
            std::lock_guard<std::mutex> lock(mu);
            errors.push_back(key + ": gave up after 200 attempts");
            return;
          }
          try {
            const JobSnapshot j = client.Submit(seq, spec);
            {
              std::lock_guard<std::mutex> lock(mu);
              key_to_id[key] = j.id;
              ids_seen_for_key[key].insert(j.id);
            }
            const JobSnapshot done = client.Watch(j.id, false);
            if (done.state != JobState::kSucceeded) {
              std::lock_guard<std::mutex> lock(mu);
              errors.push_back(key + " -> " + j.id + ": " + ToString(done.state) + " " + done.error_message);
            }
            submitted.fetch_add(1);
            break;
          } catch (const std::exception&) {
            retries.fetch_add(1);
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
          }
        }
      }
    });
  }

  std::vector<double> rss;  // sampled every second from the live server
  int restarts_done = 0;
  int metrics_port = MetricsPort(server);
  double rss_after_warmup = 0;
  double last_start = 0;  // elapsed() when the current server process started
  while (elapsed() < seconds) {
    std::this_thread::sleep_for(std::chrono::seconds(1));
    const double v = metrics_port > 0 ? ScrapeValue(metrics_port, "process_resident_memory_bytes") : std::nan("");
    if (std::isfinite(v)) rss.push_back(v);
    // Warm-up: 10 s (or a fifth of the run) after the server process (re)started.
    if (rss_after_warmup == 0 && elapsed() - last_start > std::min(10.0, seconds * 0.2) && std::isfinite(v)) {
      rss_after_warmup = v;
    }
    if (restarts_done < restarts && elapsed() > seconds * double(restarts_done + 1) / double(restarts + 1)) {
      Kill9(&server);
      server = StartChild(D3FLOW_TEST_SERVE_BIN, dir, flags);
      if (server.target != target) {
        ADD_FAILURE() << "restart failed: " << server.Log();
        break;
      }
      metrics_port = MetricsPort(server);
      rss_after_warmup = 0;  // a new process warms up again
      last_start = elapsed();
      ++restarts_done;
      std::fprintf(stderr, "soak: restart %d after %.1f s\n", restarts_done, elapsed());
    }
  }
  stop = true;
  for (auto& t : threads) t.join();
  const double rss_end = metrics_port > 0 ? ScrapeValue(metrics_port, "process_resident_memory_bytes") : 0;

  for (const std::string& e : errors) ADD_FAILURE() << e;
  // Zero duplicated: one id per key, ever; zero lost: each of them listed, SUCCEEDED.
  std::set<std::string> ids;
  for (const auto& kv : ids_seen_for_key) {
    EXPECT_EQ(kv.second.size(), 1u) << kv.first << " got several job ids";
    ids.insert(kv.second.begin(), kv.second.end());
  }
  EvaluationClient client([&] {
    ClientOptions o;
    o.target = target;
    o.timeout_s = 30;
    return o;
  }());
  // Every id the clients hold is a SUCCEEDED job on the (restarted) server ...
  int got_succeeded = 0;
  for (const std::string& id : ids) {
    try {
      const JobSnapshot s = client.Get(id);
      if (s.state == JobState::kSucceeded) ++got_succeeded;
    } catch (const std::exception& e) {
      ADD_FAILURE() << id << " lost: " << e.what();
    }
  }
  EXPECT_EQ(got_succeeded, int(ids.size()));
  // ... and the server holds no other job (a duplicate would be one more): the per-state gauges add up to it.
  const std::string scrape = HttpGet(metrics_port, "/metrics");
  double held = 0;
  for (const char* st : {"queued", "running", "succeeded", "failed", "cancelled"}) {
    held += SeriesValue(scrape, std::string("d3flow_eval_jobs{state=\"") + st + "\"}");
  }
  EXPECT_EQ(held, double(ids.size())) << "jobs on the server != jobs the clients hold (lost or duplicated)";
  // ListJobs (one page of at most 1000) agrees when it holds them all.
  const std::vector<JobSnapshot> listed = client.List(1000);
  std::set<std::string> listed_ids;
  int listed_succeeded = 0;
  for (const JobSnapshot& s : listed) {
    listed_ids.insert(s.id);
    if (s.state == JobState::kSucceeded) ++listed_succeeded;
  }
  if (ids.size() < 1000) {
    EXPECT_EQ(listed_ids, ids) << "ListJobs != jobs the clients hold";
    EXPECT_EQ(listed_succeeded, int(listed.size()));
  }
  // Spot-check results across the restart: the first and the last job.
  if (!ids.empty()) {
    EXPECT_GE(client.Result(*ids.begin()).trajectory.size(), 3u);
    EXPECT_GE(client.Result(*ids.rbegin()).trajectory.size(), 3u);
  }
  EXPECT_EQ(restarts_done, restarts);
  EXPECT_EQ(int(ids.size()), submitted.load()) << "a key finished without exactly one job";
  EXPECT_GT(submitted.load(), clients * 3) << "too few jobs for a soak";
  double rss_min = 0, rss_max = 0;
  for (double v : rss) {
    rss_min = rss_min == 0 ? v : std::min(rss_min, v);
    rss_max = std::max(rss_max, v);
  }
  std::printf("soak: %.0f s, %d clients, %d restart(s) (kill -9): %d jobs, %zu listed, %d succeeded (GetJob), "
              "%d client retries, server holds %.0f jobs; server RSS after warm-up %.1f MB, at the end %.1f MB "
              "(min %.1f, max %.1f over %zu samples)\n",
              elapsed(), clients, restarts_done, submitted.load(), listed.size(), got_succeeded, retries.load(),
              held, rss_after_warmup / 1e6, rss_end / 1e6, rss_min / 1e6, rss_max / 1e6, rss.size());
  if (rss_growth_max > 0 && rss_after_warmup > 0) {
    EXPECT_LE(rss_end, rss_after_warmup * (1 + rss_growth_max)) << "server RSS grew after warm-up";
  }
  ASSERT_EQ(::kill(server.pid, SIGTERM), 0);
  EXPECT_EQ(WaitChild(&server, 30), 0);
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
