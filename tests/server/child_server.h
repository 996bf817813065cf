// A test server in a child process (tests/server/serve_main.cc): start with flags, kill -9, restart on the same
// state dir. stdout/stderr go to a log file the test can read (e.g. a start-up error naming a corrupt store).
// 127.0.0.1 only.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {

// Owns the child: the destructor SIGKILLs it when still running (a failed ASSERT leaves no server behind).
struct ChildServer {
  ChildServer() = default;
  ChildServer(const ChildServer&) = delete;
  ChildServer& operator=(const ChildServer&) = delete;
  ChildServer(ChildServer&& o) noexcept { *this = std::move(o); }
  ChildServer& operator=(ChildServer&& o) noexcept {
    if (this != &o) {
      Reap();
      pid = o.pid;
      target = std::move(o.target);
      log_path = std::move(o.log_path);
      o.pid = -1;
    }
    return *this;
  }
  ~ChildServer() { Reap(); }
  void Reap() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      int status = 0;
      ::waitpid(pid, &status, 0);
      pid = -1;
    }
  }
  pid_t pid = -1;
  std::string target;    // host:port once serving ("" when it did not start)
  std::string log_path;  // its stdout + stderr
  std::string Log() const {
    std::ifstream f(log_path);
    std::stringstream s;
    s << f.rdbuf();
    return s.str();
  }
};

// Starts serve_main with `flags`; waits (bounded) for its port file. file_size_limit > 0: RLIMIT_FSIZE of the
// child (SIGXFSZ ignored, so writes fail with EFBIG: a full disk as the process sees it).
inline ChildServer StartChild(const std::string& bin, const std::string& scratch, const std::vector<std::string>& flags,
                              double grace_s = 5, long file_size_limit = 0, double wait_s = 30) {
  static int n = 0;
  ChildServer c;
  const std::string port_file = scratch + "/port." + std::to_string(::getpid()) + "." + std::to_string(++n);
  c.log_path = port_file + ".log";
  std::remove(port_file.c_str());
  c.pid = ::fork();
  if (c.pid == 0) {
    const int fd = ::open(c.log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    if (file_size_limit > 0) {
      ::signal(SIGXFSZ, SIG_IGN);
      rlimit rl{rlim_t(file_size_limit), rlim_t(file_size_limit)};
      ::setrlimit(RLIMIT_FSIZE, &rl);
    }
    const std::string grace = std::to_string(grace_s);
    std::vector<const char*> argv{bin.c_str(), port_file.c_str(), grace.c_str()};
    for (const std::string& f : flags) argv.push_back(f.c_str());
    argv.push_back(nullptr);
    ::execv(bin.c_str(), const_cast<char* const*>(argv.data()));
    ::_exit(127);
  }
  WaitFor([&] {
    std::ifstream f(port_file);
    if (f >> c.target) return true;
    int status = 0;
    return ::waitpid(c.pid, &status, WNOHANG) == c.pid ? (c.pid = -1, true) : false;  // exited at start
  }, wait_s);
  return c;
}

// Waits (bounded) for the child; returns its exit status, -1 on timeout (then kills it), -2 when signalled.
inline int WaitChild(ChildServer* c, double timeout_s) {
  if (c->pid <= 0) return -3;
  int status = 0;
  const bool done = WaitFor([&] { return ::waitpid(c->pid, &status, WNOHANG) == c->pid; }, timeout_s);
  if (!done) {
    ::kill(c->pid, SIGKILL);
    ::waitpid(c->pid, &status, 0);
    c->pid = -1;
    return -1;
  }
  c->pid = -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -2;
}

inline void Kill9(ChildServer* c) { c->Reap(); }

// A fresh scratch directory under the test temp dir.
inline std::string ScratchDir(const std::string& name) {
  const std::string d = ::testing::TempDir() + "/d3flow_" + name + "_" + std::to_string(::getpid());
  const std::string cmd = "rm -rf '" + d + "' && mkdir -p '" + d + "'";
  if (std::system(cmd.c_str()) != 0) return "";
  return d;
}

// A free 127.0.0.1 port (bound then released; a restarted child reuses it so clients keep their target).
inline int FreeLoopbackPort() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = 0;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(a);
  int port = -1;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0) {
    port = ntohs(a.sin_port);
  }
  ::close(fd);
  return port;
}

}  // namespace testing
}  // namespace server
}  // namespace d3flow
