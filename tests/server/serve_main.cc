// test_serve: `d3flow serve`'s loop (RunServeUntilSignal: SIGTERM -> drain) with the test VO runner, run as a
// child process by drain_test. Usage: test_serve <port-file> <drain-grace-s>. Listens on 127.0.0.1 only.
#include <cstdio>
#include <cstdlib>
#include <exception>

#include "server/serve.h"
#include "tests/server/vo_runner.h"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s <port-file> <drain-grace-s>\n", argv[0]);
    return 2;
  }
  try {
    d3flow::server::ServeOptions o;
    o.server.address = "127.0.0.1:0";
    o.server.metrics_host = "127.0.0.1";
    o.server.metrics_port = 0;
    o.server.drain_grace_s = std::atof(argv[2]);
    o.port_file = argv[1];
    return d3flow::server::RunServeUntilSignal(o, std::make_shared<d3flow::server::testing::VoJobRunner>());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "test_serve: %s\n", e.what());
    return 3;
  }
}
