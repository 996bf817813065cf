// Concurrency on a real server at 127.0.0.1 (free port) with the cheap test runner: 16 clients at once (every
// accepted job completes), a small queue answering RESOURCE_EXHAUSTED, cancellation mid-job freeing the worker and
// the queue slot, and clients that disconnect mid-upload freeing their upload slot -- each freed resource seen
// through ListJobs and /metrics. Also built with AddressSanitizer + UBSan (tests/server/sanitize.sh).
#include <gtest/gtest.h>

#include <atomic>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "server/image_codec.h"
#include "tests/server/cheap_runner.h"
#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

constexpr int kClients = 16;

std::shared_ptr<JobRunner> Cheap() { return std::make_shared<CheapJobRunner>(); }

// Starts `kClients` threads together (a spin barrier) and runs body(i) in each; joins them all.
template <typename Fn>
void RunClients(int n, Fn body) {
  std::atomic<int> ready{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < n; ++i) {
    threads.emplace_back([&, i] {
      ready.fetch_add(1);
      while (ready.load() < n) std::this_thread::yield();
      body(i);
    });
  }
  for (auto& t : threads) t.join();
}

std::string Series(const std::string& method, const std::string& code) {
  return "d3flow_eval_requests_total{code=\"" + code + "\",method=\"" + method + "\"}";
}

TEST(ConcurrencyTest, SixteenClientsEveryJobCompletes) {
  ServerOptions o = LoopbackOptions();
  o.workers = 2;
  o.queue_capacity = kClients;
  o.max_concurrent_uploads = kClients;
  TestServer ts(o, Cheap());
  std::mutex mu;
  std::set<std::string> ids;
  std::vector<std::string> errors;
  RunClients(kClients, [&](int i) {
    try {
      EvaluationClient client(ts.client_options());
      const data::Sequence seq = SynthSequence(6, 64, 48, 1, uint64_t(100 + i));
      const JobSnapshot job = client.Submit(seq, SubmitSpec{});
      const JobSnapshot done = client.Watch(job.id, i % 2 == 0);
      const ClientResult r = client.Result(job.id);
      std::lock_guard<std::mutex> lock(mu);
      ids.insert(job.id);
      if (done.state != JobState::kSucceeded) errors.push_back(job.id + ": " + done.error_message);
      if (r.trajectory.size() != 6u || r.trajectory.timestamps[5] != seq.timestamps[5]) {
        errors.push_back(job.id + ": wrong trajectory");
      }
      if (!r.evaluated || r.Find("ape_trans") == nullptr || r.Find("ape_trans")->rmse > 1e-6) {
        errors.push_back(job.id + ": not evaluated (" + r.evaluation_note + ")");
      }
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lock(mu);
      errors.push_back(std::string("client ") + std::to_string(i) + ": " + e.what());
    }
  });
  EXPECT_TRUE(errors.empty()) << errors.size() << " errors, first: " << (errors.empty() ? "" : errors[0]);
  EXPECT_EQ(ids.size(), size_t(kClients));
  EvaluationClient client(ts.client_options());
  const auto jobs = client.List();
  ASSERT_EQ(jobs.size(), size_t(kClients));
  for (const JobSnapshot& j : jobs) EXPECT_EQ(j.state, JobState::kSucceeded) << j.id;
  const std::string body = HttpGet(ts.server->metrics_port(), "/metrics");
  EXPECT_EQ(SeriesValue(body, Series("Submit", "OK")), kClients) << body;
  EXPECT_EQ(SeriesValue(body, "d3flow_eval_jobs{state=\"succeeded\"}"), kClients);
  EXPECT_EQ(SeriesValue(body, "d3flow_eval_queue_depth"), 0);
  EXPECT_EQ(SeriesValue(body, "d3flow_eval_uploads_active"), 0);
}

TEST(ConcurrencyTest, SmallQueueAnswersResourceExhausted) {
  ServerOptions o = LoopbackOptions();
  o.workers = 1;
  o.queue_capacity = 2;
  o.max_concurrent_uploads = kClients;
  TestServer ts(o, Cheap());
  std::atomic<int> accepted{0}, refused{0};
  std::mutex mu;
  std::vector<std::string> errors;
  RunClients(kClients, [&](int i) {
    EvaluationClient client(ts.client_options());
    SubmitSpec slow;
    slow.options["throttle_ms"] = "100";  // ~0.5 s per job: the queue stays full while the others upload
    JobSnapshot job;
    try {
      job = client.Submit(SynthSequence(5, 64, 48, 1, uint64_t(200 + i)), slow);
    } catch (const ServiceError& e) {
      std::lock_guard<std::mutex> lock(mu);
      if (e.code() == Code::kResourceExhausted && std::string(e.what()).find("queue full") != std::string::npos) {
        ++refused;
      } else {
        errors.push_back(std::string("submit: ") + CodeName(e.code()) + " " + e.what());
      }
      return;
    }
    ++accepted;
    const JobSnapshot done = client.Watch(job.id, false);
    if (done.state != JobState::kSucceeded) {
      std::lock_guard<std::mutex> lock(mu);
      errors.push_back(job.id + " " + ToString(done.state) + ": " + done.error_message);
    }
  });
  EXPECT_TRUE(errors.empty()) << errors.size() << " errors, first: " << (errors.empty() ? "" : errors[0]);
  EXPECT_EQ(accepted + refused, kClients);
  EXPECT_GE(accepted.load(), 2);  // the two queue slots at least (three when the worker took one meanwhile)
  EXPECT_GE(refused.load(), 1);
  const std::string body = HttpGet(ts.server->metrics_port(), "/metrics");
  EXPECT_EQ(SeriesValue(body, Series("Submit", "RESOURCE_EXHAUSTED")), refused.load()) << body;
  EXPECT_EQ(SeriesValue(body, Series("Submit", "OK")), accepted.load());
  EXPECT_EQ(SeriesValue(body, "d3flow_eval_jobs{state=\"succeeded\"}"), accepted.load());
  EXPECT_EQ(SeriesValue(body, "d3flow_eval_queue_depth"), 0);
}

TEST(ConcurrencyTest, CancelMidJobFreesWorkerAndQueueSlot) {
  ServerOptions o = LoopbackOptions();
  o.workers = 1;
  o.queue_capacity = 1;
  TestServer ts(o, Cheap());
  EvaluationClient client(ts.client_options());
  SubmitSpec slow;
  slow.options["throttle_ms"] = "50";
  const data::Sequence seq = SynthSequence(200, 64, 48);  // 10 s per job unless cancelled
  const JobSnapshot a = client.Submit(seq, slow);
  ASSERT_TRUE(WaitFor([&] { return client.Get(a.id).frames_processed >= 2; }, 20));
  const JobSnapshot b = client.Submit(seq, slow);
  EXPECT_EQ(client.Get(b.id).state, JobState::kQueued);
  const int mport = ts.server->metrics_port();
  EXPECT_EQ(ScrapeValue(mport, "d3flow_eval_queue_depth"), 1);
  try {
    client.Submit(seq, slow);
    ADD_FAILURE() << "a third job was accepted with the queue full";
  } catch (const ServiceError& e) {
    EXPECT_EQ(e.code(), Code::kResourceExhausted) << e.what();
  }
  // Cancel the running job mid-run: it stops within a frame, the worker takes b, the queue slot is free again.
  client.Cancel(a.id);
  const JobSnapshot fa = client.Watch(a.id, false);
  EXPECT_EQ(fa.state, JobState::kCancelled);
  EXPECT_GT(fa.frames_processed, 0);
  EXPECT_LT(fa.frames_processed, 200);
  ASSERT_TRUE(WaitFor([&] { return client.Get(b.id).state == JobState::kRunning; }, 10));
  EXPECT_EQ(ScrapeValue(mport, "d3flow_eval_queue_depth"), 0);
  EXPECT_EQ(ScrapeValue(mport, "d3flow_eval_jobs{state=\"running\"}"), 1);
  const JobSnapshot c = client.Submit(SynthSequence(4, 64, 48), SubmitSpec{});  // the freed slot
  EXPECT_EQ(client.Get(c.id).state, JobState::kQueued);
  // Cancel b mid-job too: c runs and completes.
  client.Cancel(b.id);
  EXPECT_EQ(client.Watch(b.id, false).state, JobState::kCancelled);
  EXPECT_EQ(client.Watch(c.id, false).state, JobState::kSucceeded);
  std::map<JobState, int> states;
  for (const JobSnapshot& j : client.List()) states[j.state]++;
  EXPECT_EQ(states[JobState::kCancelled], 2);
  EXPECT_EQ(states[JobState::kSucceeded], 1);
  EXPECT_TRUE(WaitFor([&] { return ts.server->jobs().running() == 0; }, 5));  // the worker returns just after
  EXPECT_EQ(ScrapeValue(mport, "d3flow_eval_jobs{state=\"cancelled\"}"), 2);
}

// Header and two of five frames, then the client goes away: by TryCancel (what a killed client's transport does
// to the stream) or by its deadline running out while it stalls.
TEST(ConcurrencyTest, DisconnectMidUploadFreesUploadSlot) {
  ServerOptions o = LoopbackOptions();
  o.max_concurrent_uploads = 1;
  TestServer ts(o, Cheap());
  const int mport = ts.server->metrics_port();
  const std::string png = EncodePngRgb(data::ImageU8(64, 48, 3, 90));
  auto frame = [&](int i) {
    v1::SubmitRequest r;
    r.mutable_frame()->set_index(i);
    r.mutable_frame()->set_left(png);
    return r;
  };
  for (int variant = 0; variant < 2; ++variant) {
    SCOPED_TRACE(variant == 0 ? "TryCancel" : "client deadline");
    auto stub = RawStub(ts.target());
    {
      grpc::ClientContext ctx;
      SetDeadline(&ctx, variant == 0 ? 30 : 1.5);
      v1::Job job;
      auto w = stub->Submit(&ctx, &job);
      ASSERT_TRUE(w->Write(Header(5)));
      ASSERT_TRUE(w->Write(frame(0)));
      ASSERT_TRUE(w->Write(frame(1)));
      ASSERT_TRUE(WaitFor([&] { return ScrapeValue(mport, "d3flow_eval_uploads_active") == 1; }, 10));
      // The one upload slot is taken.
      v1::Job other;
      const grpc::Status busy = RawSubmit(RawStub(ts.target()).get(), {Header(1), frame(0)}, &other);
      EXPECT_EQ(busy.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << busy.error_message();
      if (variant == 0) ctx.TryCancel();
      const grpc::Status s = w->Finish();
      EXPECT_EQ(s.error_code(), variant == 0 ? grpc::StatusCode::CANCELLED : grpc::StatusCode::DEADLINE_EXCEEDED)
          << s.error_message();
    }
    // The server notices, drops the partial upload and frees the slot; no job was made.
    EXPECT_TRUE(WaitFor([&] { return ScrapeValue(mport, "d3flow_eval_uploads_active") == 0; }, 10));
    EXPECT_EQ(ts.server->jobs().List(100, nullptr).size(), size_t(variant));
    EXPECT_TRUE(WaitFor([&] { return ScrapeValue(mport, Series("Submit", "CANCELLED")) == variant + 1; }, 10));
    // The slot is usable again: a complete upload is accepted and runs.
    EvaluationClient client(ts.client_options());
    const JobSnapshot job = client.Submit(SynthSequence(3, 64, 48), SubmitSpec{});
    EXPECT_EQ(client.Watch(job.id, false).state, JobState::kSucceeded);
  }
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
