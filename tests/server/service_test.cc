// EvaluationService end to end on a real server at 127.0.0.1 (free port): submit -> watch -> result, every
// status code from a real bad request, cancellation, queue full, deadlines, idempotency, TTL, auth, TLS, health.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <new>

#include "grpc/health/v1/health.grpc.pb.h"
#include "server/image_codec.h"
#include "server/job_manager.h"
#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

std::string TinyPng(int w = 64, int h = 48) {
  data::ImageU8 img(w, h, 3, 100);
  return EncodePngRgb(img);
}

v1::SubmitRequest FrameMsg(int index, const std::string& png) {
  v1::SubmitRequest r;
  r.mutable_frame()->set_index(index);
  r.mutable_frame()->set_left(png);
  return r;
}

void ExpectCode(const grpc::Status& s, grpc::StatusCode code, const std::string& text) {
  EXPECT_EQ(s.error_code(), code) << s.error_message();
  EXPECT_NE(s.error_message().find(text), std::string::npos) << "'" << s.error_message() << "' lacks '" << text << "'";
}

TEST(ServiceTest, SubmitWatchResult) {
  TestServer ts(LoopbackOptions());
  EvaluationClient client(ts.client_options());
  EXPECT_EQ(client.Health(), "SERVING");
  EXPECT_EQ(client.Health("d3flow.v1.EvaluationService"), "SERVING");
  const data::Sequence seq = SynthSequence(12);
  int sent = 0;
  const JobSnapshot job = client.Submit(seq, SubmitSpec{}, [&](int done, int) { sent = done; });
  EXPECT_EQ(sent, 12);
  EXPECT_FALSE(job.id.empty());
  EXPECT_TRUE(job.has_ground_truth);
  int updates = 0;
  size_t max_poses = 0;
  const JobSnapshot final_job = client.Watch(job.id, true, [&](const JobSnapshot& s, const eval::Trajectory& poses) {
    ++updates;
    max_poses = std::max(max_poses, poses.size());
    EXPECT_LE(int(poses.size()), s.frames_total);
  });
  EXPECT_EQ(final_job.state, JobState::kSucceeded) << final_job.error_message;
  EXPECT_GE(updates, 2);
  EXPECT_EQ(max_poses, 12u);
  const ClientResult r = client.Result(job.id);
  ASSERT_EQ(r.trajectory.size(), 12u);
  EXPECT_DOUBLE_EQ(r.trajectory.timestamps[3], seq.timestamps[3]);
  ASSERT_TRUE(r.evaluated);
  const ClientMetric* ape = r.Find("ape_trans");
  ASSERT_NE(ape, nullptr);
  EXPECT_EQ(ape->count, 12u);
  EXPECT_TRUE(std::isfinite(ape->rmse));
  EXPECT_NE(r.Find("rpe_trans"), nullptr);
  EXPECT_EQ(r.alignment_method, "sim3");
  EXPECT_NE(r.report_markdown.find("ape_trans"), std::string::npos);
  EXPECT_EQ(client.Get(job.id).state, JobState::kSucceeded);
  const auto jobs = client.List();
  ASSERT_EQ(jobs.size(), 1u);
  EXPECT_EQ(jobs[0].id, job.id);
}

TEST(ServiceTest, RgbdWithoutGroundTruth) {
  TestServer ts(LoopbackOptions());
  EvaluationClient client(ts.client_options());
  SubmitSpec spec;
  spec.mode = slam::Mode::kRgbd;
  spec.send_ground_truth = false;
  const JobSnapshot job = client.Submit(SynthSequence(6), spec);
  EXPECT_FALSE(job.has_ground_truth);
  EXPECT_EQ(client.Watch(job.id, false).state, JobState::kSucceeded);
  const ClientResult r = client.Result(job.id);
  EXPECT_FALSE(r.evaluated);
  EXPECT_EQ(r.trajectory.size(), 6u);
}

TEST(ServiceTest, InvalidArgumentNamesTheField) {
  ServerOptions o = LoopbackOptions();
  TestServer ts(o);
  auto stub = RawStub(ts.target());
  v1::Job job;
  {
    auto h = Header(1);
    h.mutable_header()->mutable_intrinsics()->set_fx(0);
    ExpectCode(RawSubmit(stub.get(), {h, FrameMsg(0, TinyPng())}, &job), grpc::StatusCode::INVALID_ARGUMENT,
               "header.intrinsics.fx");
  }
  {
    auto h = Header(1);
    h.mutable_header()->mutable_intrinsics()->set_cy(-3);
    ExpectCode(RawSubmit(stub.get(), {h}, &job), grpc::StatusCode::INVALID_ARGUMENT, "header.intrinsics.cy");
  }
  {
    auto h = Header(1);
    h.mutable_header()->set_name("");
    ExpectCode(RawSubmit(stub.get(), {h}, &job), grpc::StatusCode::INVALID_ARGUMENT, "header.name");
  }
  {
    auto h = Header(1);
    h.mutable_header()->set_mode(v1::MODE_UNSPECIFIED);
    ExpectCode(RawSubmit(stub.get(), {h}, &job), grpc::StatusCode::INVALID_ARGUMENT, "header.mode");
  }
  {
    auto h = Header(1);
    h.mutable_header()->set_mode(v1::MODE_STEREO);
    ExpectCode(RawSubmit(stub.get(), {h}, &job), grpc::StatusCode::INVALID_ARGUMENT, "header.baseline");
  }
  {
    auto h = Header(2);
    h.mutable_header()->add_timestamps(0.0);
    ExpectCode(RawSubmit(stub.get(), {h}, &job), grpc::StatusCode::INVALID_ARGUMENT, "header.timestamps");
  }
  {
    auto h = Header(1);
    h.mutable_header()->mutable_eval()->set_alignment("bogus");
    ExpectCode(RawSubmit(stub.get(), {h}, &job), grpc::StatusCode::INVALID_ARGUMENT, "header.eval");
  }
  // Undecodable image.
  ExpectCode(RawSubmit(stub.get(), {Header(1), FrameMsg(0, "this is not a png")}, &job),
             grpc::StatusCode::INVALID_ARGUMENT, "frame 0 left: undecodable image");
  // Truncated PNG.
  const std::string png = TinyPng();
  ExpectCode(RawSubmit(stub.get(), {Header(1), FrameMsg(0, png.substr(0, png.size() / 3))}, &job),
             grpc::StatusCode::INVALID_ARGUMENT, "frame 0 left");
  // The full decodes run behind the stream (upload.h): a truncated frame among good ones is still refused and
  // named, and it is the error reported when a later frame fails a check of its own.
  {
    std::vector<v1::SubmitRequest> msgs = {Header(12)};
    for (int i = 0; i < 12; ++i) msgs.push_back(FrameMsg(i, i == 3 ? png.substr(0, png.size() / 2) : png));
    ExpectCode(RawSubmit(stub.get(), msgs, &job), grpc::StatusCode::INVALID_ARGUMENT, "frame 3 left");
    ExpectCode(RawSubmit(stub.get(), {Header(2), FrameMsg(0, png.substr(0, png.size() / 2)), FrameMsg(1, TinyPng(32, 48))},
                         &job),
               grpc::StatusCode::INVALID_ARGUMENT, "frame 0 left");
  }
  // Wrong index, fewer frames than declared, size change.
  ExpectCode(RawSubmit(stub.get(), {Header(2), FrameMsg(1, png)}, &job), grpc::StatusCode::INVALID_ARGUMENT,
             "frame.index = 1, expected 0");
  ExpectCode(RawSubmit(stub.get(), {Header(2), FrameMsg(0, png)}, &job), grpc::StatusCode::INVALID_ARGUMENT,
             "header.num_frames = 2");
  ExpectCode(RawSubmit(stub.get(), {Header(2), FrameMsg(0, png), FrameMsg(1, TinyPng(32, 48))}, &job),
             grpc::StatusCode::INVALID_ARGUMENT, "frame 1 left is 32x48");
  EXPECT_EQ(ts.server->jobs().List(100, nullptr).size(), 0u);
}

TEST(ServiceTest, FailedPreconditionOutOfRangeNotFound) {
  ServerOptions o = LoopbackOptions();
  o.max_frames_per_job = 5;
  o.max_image_width = 64;
  o.max_image_height = 64;
  TestServer ts(o);
  auto stub = RawStub(ts.target());
  v1::Job job;
  const std::string png = TinyPng();
  ExpectCode(RawSubmit(stub.get(), {FrameMsg(0, png), Header(1)}, &job), grpc::StatusCode::FAILED_PRECONDITION,
             "frame before header");
  ExpectCode(RawSubmit(stub.get(), {Header(1), Header(1)}, &job), grpc::StatusCode::FAILED_PRECONDITION,
             "second header");
  ExpectCode(RawSubmit(stub.get(), {Header(6)}, &job), grpc::StatusCode::OUT_OF_RANGE, "header.num_frames = 6");
  ExpectCode(RawSubmit(stub.get(), {Header(1), FrameMsg(0, png), FrameMsg(1, png)}, &job),
             grpc::StatusCode::OUT_OF_RANGE, "beyond header.num_frames");
  ExpectCode(RawSubmit(stub.get(), {Header(1), FrameMsg(0, TinyPng(80, 48))}, &job), grpc::StatusCode::OUT_OF_RANGE,
             "above the server limit 64x64");
  // NOT_FOUND on every by-id call.
  EvaluationClient client(ts.client_options());
  for (int k = 0; k < 4; ++k) {
    try {
      if (k == 0) client.Get("job-nope");
      if (k == 1) client.Cancel("job-nope");
      if (k == 2) client.Result("job-nope");
      if (k == 3) client.Watch("job-nope", false);
      ADD_FAILURE() << "call " << k << " did not fail";
    } catch (const ServiceError& e) {
      EXPECT_EQ(e.code(), Code::kNotFound) << e.what();
    }
  }
  // GetResult before the job succeeded: FAILED_PRECONDITION.
  SubmitSpec slow;
  slow.options["throttle_ms"] = "100";
  const JobSnapshot j = client.Submit(SynthSequence(5, 64, 48), slow);
  try {
    client.Result(j.id);
    ADD_FAILURE() << "GetResult of an unfinished job succeeded";
  } catch (const ServiceError& e) {
    EXPECT_EQ(e.code(), Code::kFailedPrecondition) << e.what();
  }
  EXPECT_EQ(client.Watch(j.id, false).state, JobState::kSucceeded);
}

// The size limit is checked on the PNG/JPEG header, before anything is decoded: a 64x48 PNG whose IHDR claims
// 30000x30000 is refused without the 2.7 GB buffer a decode would allocate; other formats are refused.
TEST(ServiceTest, OversizeImageHeaderRefusedBeforeDecoding) {
  TestServer ts(LoopbackOptions());
  auto stub = RawStub(ts.target());
  v1::Job job;
  std::string png = TinyPng();
  for (size_t at : {size_t(16), size_t(20)}) {  // IHDR width, height (big-endian); the CRC is left stale
    const uint32_t v = 30000;
    for (int k = 0; k < 4; ++k) png[at + size_t(k)] = char((v >> (24 - 8 * k)) & 0xff);
  }
  ExpectCode(RawSubmit(stub.get(), {Header(1), FrameMsg(0, png)}, &job), grpc::StatusCode::OUT_OF_RANGE,
             "frame 0 left is 30000x30000, above the server limit 2048x2048");
  ExpectCode(RawSubmit(stub.get(), {Header(1), FrameMsg(0, "BM" + std::string(64, '\0'))}, &job),
             grpc::StatusCode::INVALID_ARGUMENT, "frame 0 left: undecodable image (not a PNG/JPEG");
  EXPECT_EQ(ts.server->jobs().List(100, nullptr).size(), 0u);
  EvaluationClient client(ts.client_options());  // still serving
  EXPECT_EQ(client.Watch(client.Submit(SynthSequence(2, 64, 48), SubmitSpec{}).id, false).state, JobState::kSucceeded);
}

TEST(ServiceTest, MessageSizeLimit) {
  ServerOptions o = LoopbackOptions();
  o.max_message_bytes = 64 * 1024;
  TestServer ts(o);
  auto stub = RawStub(ts.target());
  v1::Job job;
  auto frame = FrameMsg(0, std::string(200 * 1024, 'x'));
  const grpc::Status s = RawSubmit(stub.get(), {Header(1), frame}, &job);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << s.error_message();
}

TEST(ServiceTest, QueueFullAndConcurrentUploads) {
  ServerOptions o = LoopbackOptions();
  o.workers = 1;
  o.queue_capacity = 1;
  TestServer ts(o);
  EvaluationClient client(ts.client_options());
  SubmitSpec slow;
  slow.options["throttle_ms"] = "200";
  const data::Sequence seq = SynthSequence(10, 64, 48);
  const JobSnapshot a = client.Submit(seq, slow);
  ASSERT_TRUE(WaitFor([&] { return client.Get(a.id).state == JobState::kRunning; }, 20));
  const JobSnapshot b = client.Submit(seq, slow);
  EXPECT_EQ(client.Get(b.id).state, JobState::kQueued);
  EXPECT_EQ(client.Get(b.id).queue_position, 0);
  try {
    client.Submit(seq, slow);
    ADD_FAILURE() << "third job accepted with a full queue";
  } catch (const ServiceError& e) {
    EXPECT_EQ(e.code(), Code::kResourceExhausted) << e.what();
    EXPECT_NE(std::string(e.what()).find("queue full"), std::string::npos);
  }
  EXPECT_EQ(client.Cancel(b.id).state, JobState::kCancelled);
  client.Cancel(a.id);
  EXPECT_EQ(client.Watch(a.id, false).state, JobState::kCancelled);
}

TEST(ServiceTest, TooManyConcurrentUploads) {
  ServerOptions o = LoopbackOptions();
  o.max_concurrent_uploads = 1;
  TestServer ts(o);
  auto stub = RawStub(ts.target());
  // Hold one upload open (header sent, no frames yet), then try a second.
  grpc::ClientContext ctx;
  SetDeadline(&ctx);
  v1::Job job1;
  auto w = stub->Submit(&ctx, &job1);
  ASSERT_TRUE(w->Write(Header(1)));
  // The first stream holds its slot once its handler runs; on a loaded machine that can lag the client's Write.
  metrics::Gauge* active = ts.registry->GetGauge("d3flow_eval_uploads_active", "Submit streams being received now");
  ASSERT_TRUE(WaitFor([&] { return active->Value() >= 1; }, 20)) << "the held upload never reached the server";
  v1::Job job2;
  ASSERT_TRUE(WaitFor([&] {
    grpc::Status s = RawSubmit(stub.get(), {Header(1), FrameMsg(0, TinyPng())}, &job2);
    return s.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED &&
           s.error_message().find("concurrent uploads") != std::string::npos;
  }, 10));
  ASSERT_TRUE(w->Write(FrameMsg(0, TinyPng())));
  w->WritesDone();
  EXPECT_TRUE(w->Finish().ok());
}

TEST(ServiceTest, CancelRunningAndQueued) {
  TestServer ts(LoopbackOptions());
  EvaluationClient client(ts.client_options());
  SubmitSpec slow;
  slow.options["throttle_ms"] = "100";
  const data::Sequence seq = SynthSequence(40, 64, 48);
  const JobSnapshot a = client.Submit(seq, slow);
  const JobSnapshot b = client.Submit(seq, slow);
  ASSERT_TRUE(WaitFor([&] { return client.Get(a.id).frames_processed >= 2; }, 20));
  const auto t0 = std::chrono::steady_clock::now();
  client.Cancel(a.id);
  const JobSnapshot fa = client.Watch(a.id, false);
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 2.0);
  EXPECT_EQ(fa.state, JobState::kCancelled);
  EXPECT_EQ(fa.error_code, "CANCELLED");
  EXPECT_LT(fa.frames_processed, 40);
  // b started after a was cancelled; cancel it too.
  client.Cancel(b.id);
  EXPECT_EQ(client.Watch(b.id, false).state, JobState::kCancelled);
  // Cancelling a finished job is a no-op.
  EXPECT_EQ(client.Cancel(a.id).state, JobState::kCancelled);
}

TEST(ServiceTest, DeadlineAndRunnerFailure) {
  TestServer ts(LoopbackOptions());
  EvaluationClient client(ts.client_options());
  SubmitSpec slow;
  slow.options["throttle_ms"] = "100";
  slow.deadline_s = 0.5;
  const JobSnapshot a = client.Watch(client.Submit(SynthSequence(30, 64, 48), slow).id, false);
  EXPECT_EQ(a.state, JobState::kFailed);
  EXPECT_EQ(a.error_code, "DEADLINE_EXCEEDED") << a.error_message;
  SubmitSpec failing;
  failing.options["fail_at"] = "2";
  const JobSnapshot b = client.Watch(client.Submit(SynthSequence(4, 64, 48), failing).id, false);
  EXPECT_EQ(b.state, JobState::kFailed);
  EXPECT_EQ(b.error_code, "INTERNAL");
  EXPECT_NE(b.error_message.find("failing at frame 2"), std::string::npos);
  SubmitSpec bad;
  bad.options["no_such_option"] = "1";
  const JobSnapshot c = client.Watch(client.Submit(SynthSequence(2, 64, 48), bad).id, false);
  EXPECT_EQ(c.error_code, "INVALID_ARGUMENT");
  EXPECT_NE(c.error_message.find("options.no_such_option"), std::string::npos);
}

// A runner whose first job runs out of host memory mid-run (std::bad_alloc from inside the runner, at frame 2);
// every later job runs the test VO runner unchanged.
class BadAllocOnceRunner : public VoJobRunner {
 public:
  JobOutcome Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) override {
    if (failed_.exchange(true)) return VoJobRunner::Run(job, progress, cancel);
    return VoJobRunner::Run(job, [&](const JobProgress& p) {
      if (p.frames_processed == 2) throw std::bad_alloc();
      progress(p);
    }, cancel);
  }

 private:
  std::atomic<bool> failed_{false};
};

// Out of memory fails that job with RESOURCE_EXHAUSTED naming the job and what to change; the server keeps
// serving (the next job on the same server and worker succeeds). The torch errors: slam_oom_test.
TEST(ServiceTest, OutOfMemoryFailsTheJobOnly) {
  TestServer ts(LoopbackOptions(), std::make_shared<BadAllocOnceRunner>());
  EvaluationClient client(ts.client_options());
  const JobSnapshot a = client.Watch(client.Submit(SynthSequence(4, 64, 48), SubmitSpec{}).id, false);
  EXPECT_EQ(a.state, JobState::kFailed);
  EXPECT_EQ(a.error_code, "RESOURCE_EXHAUSTED");
  for (const std::string& part : {"job " + a.id + " ran out of memory on the host", std::string("std::bad_alloc"),
                                  std::string("--workers"), std::string("max_keyframes"), std::string("height/width")}) {
    EXPECT_NE(a.error_message.find(part), std::string::npos) << "'" << a.error_message << "' lacks '" << part << "'";
  }
  const JobSnapshot b = client.Watch(client.Submit(SynthSequence(4, 64, 48), SubmitSpec{}).id, false);
  EXPECT_EQ(b.state, JobState::kSucceeded) << b.error_code << ": " << b.error_message;
  EXPECT_EQ(client.Result(b.id).trajectory.size(), 4u);
  EXPECT_EQ(client.Health(), "SERVING");
}

TEST(ServiceTest, IdempotencyKeyAndResultTtl) {
  ServerOptions o = LoopbackOptions();
  o.result_ttl_s = 1.0;
  TestServer ts(o);
  EvaluationClient client(ts.client_options());
  SubmitSpec spec;
  spec.idempotency_key = "upload-42";
  const data::Sequence seq = SynthSequence(4, 64, 48);
  const JobSnapshot a = client.Submit(seq, spec);
  const JobSnapshot b = client.Submit(seq, spec);
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(client.List().size(), 1u);
  EXPECT_EQ(client.Watch(a.id, false).state, JobState::kSucceeded);
  // After the TTL the job, its result and its key are gone.
  ASSERT_TRUE(WaitFor([&] {
    try {
      client.Get(a.id);
      return false;
    } catch (const ServiceError& e) {
      return e.code() == Code::kNotFound;
    }
  }, 10));
  const JobSnapshot c = client.Submit(seq, spec);
  EXPECT_NE(c.id, a.id);
}

TEST(ServiceTest, NoRunnerIsUnavailable) {
  TestServer ts(LoopbackOptions(), nullptr);
  EvaluationClient client(ts.client_options());
  EXPECT_EQ(client.Health(), "SERVING");
  EXPECT_EQ(client.Health("d3flow.v1.EvaluationService"), "NOT_SERVING");
  try {
    client.Submit(SynthSequence(2, 64, 48), SubmitSpec{});
    ADD_FAILURE() << "submit without a runner succeeded";
  } catch (const ServiceError& e) {
    EXPECT_EQ(e.code(), Code::kUnavailable) << e.what();
  }
}

TEST(ServiceTest, DrainingRefusesNewJobs) {
  TestServer ts(LoopbackOptions());
  EvaluationClient client(ts.client_options());
  ts.server->jobs().BeginDrain();
  try {
    client.Submit(SynthSequence(2, 64, 48), SubmitSpec{});
    ADD_FAILURE() << "submit while draining succeeded";
  } catch (const ServiceError& e) {
    EXPECT_EQ(e.code(), Code::kUnavailable) << e.what();
    EXPECT_NE(std::string(e.what()).find("draining"), std::string::npos);
  }
}

TEST(ServiceTest, BearerTokenAuth) {
  ServerOptions o = LoopbackOptions();
  o.auth_token = "s3cret-token";
  TestServer ts(o);
  const data::Sequence seq = SynthSequence(3, 64, 48);
  for (const std::string& token : {std::string(""), std::string("wrong")}) {
    EvaluationClient client(ts.client_options(token));
    try {
      client.Submit(seq, SubmitSpec{});
      ADD_FAILURE() << "submit with token '" << token << "' succeeded";
    } catch (const ServiceError& e) {
      EXPECT_EQ(e.code(), Code::kUnauthenticated) << e.what();
    }
    try {
      client.List();
      ADD_FAILURE() << "list with token '" << token << "' succeeded";
    } catch (const ServiceError& e) {
      EXPECT_EQ(e.code(), Code::kUnauthenticated) << e.what();
    }
    EXPECT_EQ(client.Health(), "SERVING");  // probes need no token
  }
  EvaluationClient good(ts.client_options("s3cret-token"));
  EXPECT_EQ(good.Watch(good.Submit(seq, SubmitSpec{}).id, false).state, JobState::kSucceeded);
}

TEST(ServiceTest, TlsWithSelfSignedCertificate) {
  const std::string dir = ::testing::TempDir() + "/d3flow_tls_" + std::to_string(::getpid());
  ASSERT_EQ(std::system(("mkdir -p " + dir).c_str()), 0);
  const std::string cmd = "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost "
                          "-addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " + dir + "/key.pem -out " +
                          dir + "/cert.pem >/dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0) GTEST_SKIP() << "openssl could not make a certificate";
  ServerOptions o = LoopbackOptions();
  o.tls_cert_file = dir + "/cert.pem";
  o.tls_key_file = dir + "/key.pem";
  TestServer ts(o);
  ClientOptions c = ts.client_options();
  c.ca_file = dir + "/cert.pem";
  c.tls_server_name = "localhost";
  EvaluationClient tls(c);
  EXPECT_EQ(tls.Watch(tls.Submit(SynthSequence(3, 64, 48), SubmitSpec{}).id, false).state, JobState::kSucceeded);
  ClientOptions plain = ts.client_options();
  plain.timeout_s = 3;
  EvaluationClient insecure(plain);
  try {
    insecure.List();
    ADD_FAILURE() << "plaintext call to a TLS server succeeded";
  } catch (const ServiceError& e) {
    EXPECT_TRUE(e.code() == Code::kUnavailable || e.code() == Code::kDeadlineExceeded) << e.what();
  }
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
