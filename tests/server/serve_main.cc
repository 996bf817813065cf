// test_serve: `d3flow serve`'s loop (RunServeUntilSignal: SIGTERM -> drain) with a test runner, run as a child
// process by drain_test, restart_test and soak_test. Listens on 127.0.0.1 only.
// Usage: test_serve <port-file> <drain-grace-s> [--state-dir DIR] [--address 127.0.0.1:PORT] [--runner vo|cheap]
//        [--restart-running requeue|fail] [--workers N] [--queue N] [--uploads N] [--ttl S] [--max-bytes B]
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>

#include "server/serve.h"
#include "tests/server/cheap_runner.h"
#include "tests/server/vo_runner.h"

int main(int argc, char** argv) {
  if (argc < 3 || argc % 2 == 0) {
    std::fprintf(stderr, "usage: %s <port-file> <drain-grace-s> [--flag value]...\n", argv[0]);
    return 2;
  }
  try {
    d3flow::server::ServeOptions o;
    o.server.address = "127.0.0.1:0";
    o.server.metrics_host = "127.0.0.1";
    o.server.metrics_port = 0;
    o.server.drain_grace_s = std::atof(argv[2]);
    o.port_file = argv[1];
    std::string runner = "vo";
    for (int i = 3; i + 1 < argc; i += 2) {
      const std::string flag = argv[i], value = argv[i + 1];
      if (flag == "--state-dir") {
        o.server.state_dir = value;
      } else if (flag == "--address") {
        if (value.rfind("127.0.0.1:", 0) != 0) throw std::runtime_error("test_serve listens on 127.0.0.1 only");
        o.server.address = value;
      } else if (flag == "--runner") {
        runner = value;
      } else if (flag == "--restart-running") {
        o.server.restart_running = value;
      } else if (flag == "--workers") {
        o.server.workers = std::atoi(value.c_str());
      } else if (flag == "--queue") {
        o.server.queue_capacity = std::atoi(value.c_str());
      } else if (flag == "--uploads") {
        o.server.max_concurrent_uploads = std::atoi(value.c_str());
      } else if (flag == "--ttl") {
        o.server.result_ttl_s = std::atof(value.c_str());
      } else if (flag == "--max-bytes") {
        o.server.state_max_bytes = std::atof(value.c_str());
      } else {
        throw std::runtime_error("unknown flag " + flag);
      }
    }
    std::shared_ptr<d3flow::server::JobRunner> r;
    if (runner == "cheap") {
      r = std::make_shared<d3flow::server::testing::CheapJobRunner>();
    } else {
      r = std::make_shared<d3flow::server::testing::VoJobRunner>();
    }
    return d3flow::server::RunServeUntilSignal(o, r);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "test_serve: %s\n", e.what());
    return 3;
  }
}
