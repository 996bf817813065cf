// Distributed training on the CPU with Gloo: 2 real processes (the train_worker helper with torchrun's
// environment) end with bit-identical parameters equal to one process with the combined batch; killing a rank
// fails the job fast with a clear error; resuming continues the loss curve bit-identically; the same 2-rank
// run across two network namespaces joined by a veth pair ("two hosts").
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <thread>

#include "tests/trainer/train_test_util.h"
#include "trainer/checkpoint.h"

namespace d3flow {
namespace train {
namespace {

using testing::ScratchDir;

int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
  socklen_t len = sizeof(a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

// Spawns argv with extra environment; stdout+stderr to log. Returns the pid.
pid_t Spawn(const std::vector<std::string>& argv, const std::vector<std::string>& env, const std::string& log) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1), ::dup2(fd, 2);
    for (const auto& e : env) ::putenv(const_cast<char*>(e.c_str()));
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execvp(args[0], args.data());
    std::perror("execvp");
    ::_exit(127);
  }
  return pid;
}

// Waits up to timeout_s; returns the exit code, or -1 (and kills it) on timeout.
int WaitFor(pid_t pid, double timeout_s) {
  const auto t0 = std::chrono::steady_clock::now();
  for (;;) {
    int status = 0;
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    if (r == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_s) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      return -1;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

std::string Slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

std::vector<at::Tensor> LoadParams(const std::string& path) {
  std::vector<at::Tensor> p;
  torch::load(p, path);
  return p;
}

std::vector<std::string> WorldEnv(int rank, int world, int port, const std::string& addr = "127.0.0.1") {
  return {"RANK=" + std::to_string(rank), "WORLD_SIZE=" + std::to_string(world), "LOCAL_RANK=" + std::to_string(rank),
          "MASTER_ADDR=" + addr, "MASTER_PORT=" + std::to_string(port), "OMP_NUM_THREADS=1"};
}

class Distributed2 : public ::testing::Test {
 protected:
  void SetUp() override {
    shard_ = dir_.path + "/s.h5";
    testing::WriteSynthShard(shard_, {});
  }
  std::vector<std::string> Worker(const std::vector<std::string>& kv) {
    std::vector<std::string> a{D3FLOW_TRAIN_WORKER, "shard=" + shard_};
    a.insert(a.end(), kv.begin(), kv.end());
    return a;
  }
  ScratchDir dir_{"dist"};
  std::string shard_;
};

TEST_F(Distributed2, TwoGlooRanksMatchEachOtherAndOneProcessWithTheCombinedBatch) {
  const int port = FreePort();
  const std::string out = dir_.path + "/run2", params = dir_.path + "/p2";
  std::vector<pid_t> pids;
  for (int r = 0; r < 2; ++r) {
    pids.push_back(Spawn(Worker({"out=" + out, "steps=5", "batch=1", "params=" + params}), WorldEnv(r, 2, port),
                         dir_.path + "/rank" + std::to_string(r) + ".log"));
  }
  for (int r = 0; r < 2; ++r) {
    EXPECT_EQ(WaitFor(pids[size_t(r)], 90), 0) << Slurp(dir_.path + "/rank" + std::to_string(r) + ".log");
  }
  auto p0 = LoadParams(params + ".rank0"), p1 = LoadParams(params + ".rank1");
  ASSERT_EQ(p0.size(), p1.size());
  for (size_t k = 0; k < p0.size(); ++k) EXPECT_TRUE(torch::equal(p0[k], p1[k])) << "parameter " << k;
  // One process, batch 2 = the same global samples per step.
  TrainOptions o = testing::FastOptions(shard_, dir_.path + "/run1");
  o.steps = 5;
  o.batch_size = 2;
  TrainResult one = RunTraining(o, Distributed::Local().get());
  double max_diff = 0;
  for (size_t k = 0; k < p0.size(); ++k)
    max_diff = std::max(max_diff, (p0[k] - one.final_parameters[k]).abs().max().item<double>());
  std::printf("2 Gloo ranks x batch 1 vs 1 process x batch 2 after 5 steps: rank0 == rank1 bitwise, "
              "max |diff| to single process %.3g\n", max_diff);
  EXPECT_LT(max_diff, 1e-5);
}

TEST_F(Distributed2, KillingOneRankEndsTheJobWithAClearError) {
  const int port = FreePort();
  const std::string out = dir_.path + "/runk", log0 = dir_.path + "/k0.log", log1 = dir_.path + "/k1.log";
  const std::string loss_log = dir_.path + "/k_loss.csv";
  pid_t r0 = Spawn(Worker({"out=" + out, "steps=100000", "timeout=20", "loss_log=" + loss_log}), WorldEnv(0, 2, port),
                   log0);
  pid_t r1 = Spawn(Worker({"out=" + out, "steps=100000", "timeout=20"}), WorldEnv(1, 2, port), log1);
  // Wait until training runs (rank 0 logged steps), then SIGKILL rank 1.
  const auto t0 = std::chrono::steady_clock::now();
  while (Slurp(loss_log).size() < 200 &&
         std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < 60) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_GT(Slurp(loss_log).size(), 0u) << Slurp(log0);
  ::kill(r1, SIGKILL);
  WaitFor(r1, 10);
  const auto tk = std::chrono::steady_clock::now();
  const int rc = WaitFor(r0, 40);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - tk).count();
  const std::string log = Slurp(log0);
  std::printf("rank 1 killed: rank 0 exited with %d after %.2f s; its error: %s\n", rc, secs,
              log.substr(log.rfind("train_worker: error") == std::string::npos ? 0 : log.rfind("train_worker: error"))
                  .c_str());
  EXPECT_NE(rc, -1) << "rank 0 hung after its peer died";
  EXPECT_NE(rc, 0);
  EXPECT_NE(log.find("failed on rank 0 of 2"), std::string::npos) << log;
}

TEST_F(Distributed2, SigtermCheckpointsOnAllRanksAndExits) {
  const int port = FreePort();
  const std::string out = dir_.path + "/runs", loss_log = dir_.path + "/s_loss.csv";
  std::vector<pid_t> pids;
  for (int r = 0; r < 2; ++r) {
    std::vector<std::string> kv{"out=" + out, "steps=100000"};
    if (r == 0) kv.push_back("loss_log=" + loss_log);
    pids.push_back(Spawn(Worker(kv), WorldEnv(r, 2, port), dir_.path + "/s" + std::to_string(r) + ".log"));
  }
  const auto t0 = std::chrono::steady_clock::now();
  while (Slurp(loss_log).size() < 100 &&
         std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < 60) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  for (pid_t p : pids) ::kill(p, SIGTERM);
  for (int r = 0; r < 2; ++r) {
    EXPECT_EQ(WaitFor(pids[size_t(r)], 30), 0) << Slurp(dir_.path + "/s" + std::to_string(r) + ".log");
  }
  const std::string ckpt = LatestCheckpoint(out);
  ASSERT_FALSE(ckpt.empty());
  std::printf("SIGTERM: both ranks exited 0, checkpoint %s\n", ckpt.c_str());
  EXPECT_NE(Slurp(dir_.path + "/s1.log").find("(stopped)"), std::string::npos);
}

TEST_F(Distributed2, ResumeContinuesTheSameLossCurve) {
  // Uninterrupted: 8 steps. Interrupted: 2 ranks stop after step 4 (checkpoint), then resume auto to 8.
  auto run = [&](const std::string& out, const std::vector<std::string>& extra, const std::string& tag) {
    const int port = FreePort();
    std::vector<pid_t> pids;
    for (int r = 0; r < 2; ++r) {
      std::vector<std::string> kv{"out=" + out, "steps=8", "loss_log=" + out + ".csv"};
      kv.insert(kv.end(), extra.begin(), extra.end());
      pids.push_back(Spawn(Worker(kv), WorldEnv(r, 2, port), dir_.path + "/" + tag + std::to_string(r) + ".log"));
    }
    for (int r = 0; r < 2; ++r) ASSERT_EQ(WaitFor(pids[size_t(r)], 90), 0)
        << Slurp(dir_.path + "/" + tag + std::to_string(r) + ".log");
  };
  const std::string full = dir_.path + "/full", cut = dir_.path + "/cut";
  run(full, {"params=" + full + "_p"}, "full");
  run(cut, {"stop_after=4"}, "cut_a");
  run(cut, {"resume=auto", "params=" + cut + "_p"}, "cut_b");
  const std::string a = Slurp(full + ".csv"), b = Slurp(cut + ".csv");
  std::printf("uninterrupted loss log:\n%sresumed-after-step-4 loss log:\n%s", a.c_str(), b.c_str());
  EXPECT_EQ(a, b);
  auto pa = LoadParams(full + "_p.rank0"), pb = LoadParams(cut + "_p.rank0");
  for (size_t k = 0; k < pa.size(); ++k) EXPECT_TRUE(torch::equal(pa[k], pb[k])) << "parameter " << k;
}

// Two "hosts": network namespaces joined by a veth pair (10.x addresses exist only inside them).
struct NetnsPair {
  std::string a, b, va, vb;
  bool ok = false;
  std::string error;
  static int Sh(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()); }
  NetnsPair() {
    const std::string id = std::to_string(::getpid() % 100000);
    a = "d3fa" + id, b = "d3fb" + id, va = "d3va" + id, vb = "d3vb" + id;
    const std::vector<std::string> cmds{
        "ip netns add " + a, "ip netns add " + b, "ip link add " + va + " type veth peer name " + vb,
        "ip link set " + va + " netns " + a, "ip link set " + vb + " netns " + b,
        "ip -n " + a + " addr add 10.213.7.1/24 dev " + va, "ip -n " + b + " addr add 10.213.7.2/24 dev " + vb,
        "ip -n " + a + " link set " + va + " up", "ip -n " + b + " link set " + vb + " up",
        "ip -n " + a + " link set lo up", "ip -n " + b + " link set lo up"};
    for (const auto& c : cmds) {
      if (Sh(c) != 0) {
        error = "'" + c + "' failed (network namespaces need CAP_SYS_ADMIN / CAP_NET_ADMIN)";
        return;
      }
    }
    ok = true;
  }
  ~NetnsPair() {
    Sh("ip netns del " + a);
    Sh("ip netns del " + b);
  }
};

TEST_F(Distributed2, TwoHostsInNetworkNamespaces) {
  if (::geteuid() != 0 || std::system("command -v ip >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "network namespaces need root and iproute2";
  }
  NetnsPair ns;
  if (!ns.ok) GTEST_SKIP() << ns.error;
  const int port = 29611;
  const std::string out = dir_.path + "/netns", params = dir_.path + "/pn";
  std::vector<pid_t> pids;
  const std::vector<std::string> nsn{ns.a, ns.b}, ifs{ns.va, ns.vb};
  for (int r = 0; r < 2; ++r) {
    std::vector<std::string> argv{"ip", "netns", "exec", nsn[size_t(r)]};
    for (auto& a : Worker({"out=" + out, "steps=4", "params=" + params, "timeout=30"})) argv.push_back(a);
    std::vector<std::string> env = WorldEnv(r, 2, port, "10.213.7.1");
    env.push_back("GLOO_SOCKET_IFNAME=" + ifs[size_t(r)]);
    pids.push_back(Spawn(argv, env, dir_.path + "/ns" + std::to_string(r) + ".log"));
  }
  for (int r = 0; r < 2; ++r) {
    EXPECT_EQ(WaitFor(pids[size_t(r)], 90), 0) << Slurp(dir_.path + "/ns" + std::to_string(r) + ".log");
  }
  auto p0 = LoadParams(params + ".rank0"), p1 = LoadParams(params + ".rank1");
  for (size_t k = 0; k < p0.size(); ++k) EXPECT_TRUE(torch::equal(p0[k], p1[k])) << "parameter " << k;
  std::printf("netns: ranks in %s (10.213.7.1) and %s (10.213.7.2) over a veth pair: parameters bit-identical\n",
              ns.a.c_str(), ns.b.c_str());
}

}  // namespace
}  // namespace train
}  // namespace d3flow
