// Helpers of the service tests: a real Server on 127.0.0.1 with a free port, synthetic sequences, raw stubs,
// and an HTTP GET for /metrics. Everything binds to loopback only.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>

#include "d3flow/v1/evaluation.grpc.pb.h"
#include "dataloader/synth.h"
#include "server/client.h"
#include "server/server.h"
#include "tests/server/vo_runner.h"

namespace d3flow {
namespace server {
namespace testing {

inline ServerOptions LoopbackOptions() {
  ServerOptions o;
  o.address = "127.0.0.1:0";
  o.metrics_host = "127.0.0.1";
  o.metrics_port = 0;
  o.workers = 1;
  o.queue_capacity = 4;
  return o;
}

// A server plus its private metrics registry (tests do not share series).
struct TestServer {
  explicit TestServer(const ServerOptions& o, std::shared_ptr<JobRunner> runner = std::make_shared<VoJobRunner>())
      : registry(std::make_unique<metrics::Registry>()),
        server(std::make_unique<Server>(o, std::move(runner), registry.get())) {
    server->Start();
  }
  std::string target() const { return "127.0.0.1:" + std::to_string(server->port()); }
  ClientOptions client_options(const std::string& token = "") const {
    ClientOptions c;
    c.target = target();
    c.token = token;
    c.timeout_s = 90;
    return c;
  }
  std::unique_ptr<metrics::Registry> registry;
  std::unique_ptr<Server> server;
};

// A small synthetic room (stereo, with depth and GT poses) rendered in memory.
inline data::Sequence SynthSequence(int frames, int width = 256, int height = 192, int dynamic_objects = 1,
                                    uint64_t seed = 7) {
  data::SynthOptions o;
  o.width = width;
  o.height = height;
  o.num_frames = frames;
  o.num_dynamic_objects = dynamic_objects;
  o.seed = seed;
  o.stereo = true;
  // AsSequence's loaders hold their own copy of the scene.
  return data::SynthScene(o).AsSequence("synth_" + std::to_string(seed));
}

inline std::unique_ptr<v1::EvaluationService::Stub> RawStub(const std::string& target) {
  return v1::EvaluationService::NewStub(grpc::CreateChannel(target, grpc::InsecureChannelCredentials()));
}

inline void SetDeadline(grpc::ClientContext* ctx, double s = 30) {
  ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(int64_t(s * 1000)));
}

// A valid header for `frames` frames of 64x48 images.
inline v1::SubmitRequest Header(int frames, const std::string& name = "raw") {
  v1::SubmitRequest r;
  auto* h = r.mutable_header();
  h->set_name(name);
  h->mutable_intrinsics()->set_fx(32);
  h->mutable_intrinsics()->set_fy(32);
  h->mutable_intrinsics()->set_cx(32);
  h->mutable_intrinsics()->set_cy(24);
  h->set_mode(v1::MODE_MONO);
  h->set_num_frames(frames);
  return r;
}

// Streams `msgs` and returns the final status (message text in *message).
inline grpc::Status RawSubmit(v1::EvaluationService::Stub* stub, const std::vector<v1::SubmitRequest>& msgs,
                              v1::Job* job, const std::string& token = "") {
  grpc::ClientContext ctx;
  SetDeadline(&ctx);
  if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
  auto w = stub->Submit(&ctx, job);
  for (const auto& m : msgs) {
    if (!w->Write(m)) break;
  }
  w->WritesDone();
  return w->Finish();
}

// GET http://127.0.0.1:port/path; returns the body ("" on failure), status line in *status.
inline std::string HttpGet(int port, const std::string& path, std::string* status = nullptr) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
    ::close(fd);
    return "";
  }
  const std::string req = "GET " + path + " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n";
  if (::send(fd, req.data(), req.size(), 0) < 0) {
    ::close(fd);
    return "";
  }
  std::string resp;
  char buf[4096];
  for (int k = 0; k < 100000; ++k) {
    const ssize_t n = ::recv(fd, buf, sizeof(buf), 0);
    if (n <= 0) break;
    resp.append(buf, size_t(n));
  }
  ::close(fd);
  const auto eol = resp.find("\r\n");
  if (status) *status = resp.substr(0, eol);
  const auto body = resp.find("\r\n\r\n");
  return body == std::string::npos ? "" : resp.substr(body + 4);
}

// The value of one series in a /metrics scrape (`series` as exposed, labels sorted by name, e.g.
// d3flow_eval_requests_total{code="OK",method="Submit"}); NaN when absent.
inline double SeriesValue(const std::string& body, const std::string& series) {
  size_t at = 0;
  while ((at = body.find(series + " ", at)) != std::string::npos) {
    if (at == 0 || body[at - 1] == '\n') return std::strtod(body.c_str() + at + series.size() + 1, nullptr);
    at += series.size();
  }
  return std::nan("");
}
inline double ScrapeValue(int metrics_port, const std::string& series) {
  return SeriesValue(HttpGet(metrics_port, "/metrics"), series);
}

// Polls until pred() or timeout; bounded.
template <typename Pred>
bool WaitFor(Pred pred, double timeout_s) {
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(int64_t(timeout_s * 1000));
  while (std::chrono::steady_clock::now() < until) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

}  // namespace testing
}  // namespace server
}  // namespace d3flow
