// Distributed training on the CPU with Gloo: 2 real processes (the train_worker helper with torchrun's
// environment) end with bit-identical parameters equal to one process with the combined batch; killing a rank
// fails the job fast with a clear error; resuming continues the loss curve bit-identically; the same 2-rank
// run across two network namespaces joined by a veth pair ("two hosts"); the all-reduce overlapped with backward
// (gradient hooks) is bit-identical to the post-backward one, also when one rank skips backward.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <thread>

#include "tests/trainer/spawn_util.h"
#include "tests/trainer/train_test_util.h"
#include "trainer/checkpoint.h"

namespace d3flow {
namespace train {
namespace {

using testing::ScratchDir;

using testing::FreePort;
using testing::Slurp;
using testing::Spawn;
using testing::WaitFor;
using testing::WorldEnv;

std::vector<at::Tensor> LoadParams(const std::string& path) {
  std::vector<at::Tensor> p;
  torch::load(p, path);
  return p;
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

// Runs 2 Gloo ranks of the worker with `kv`; returns rank 0's stdout+stderr (asserts both exit 0).
std::string RunTwoRanks(const std::vector<std::string>& argv_base, const std::string& dir, const std::string& tag,
                        double timeout_s = 120) {
  const int port = FreePort();
  std::vector<pid_t> pids;
  for (int r = 0; r < 2; ++r) {
    pids.push_back(Spawn(argv_base, WorldEnv(r, 2, port), dir + "/" + tag + std::to_string(r) + ".log"));
  }
  for (int r = 0; r < 2; ++r) {
    EXPECT_EQ(WaitFor(pids[size_t(r)], timeout_s), 0) << Slurp(dir + "/" + tag + std::to_string(r) + ".log");
  }
  return Slurp(dir + "/" + tag + "0.log");
}

std::string TimingLine(const std::string& log) {
  const size_t a = log.find("timing:");
  return a == std::string::npos ? "(no timing line)" : log.substr(a, log.find('\n', a) - a);
}

TEST_F(Distributed2, OverlappedAllReduceIsBitIdenticalToPostBackward) {
  // ~4 KB buckets: the tiny model's ~5k parameters make several buckets, so hooks issue some during backward.
  std::map<std::string, std::string> logs;
  for (const std::string mode : {"on", "off"}) {
    const std::string out = dir_.path + "/ov_" + mode;
    logs[mode] = RunTwoRanks(Worker({"out=" + out, "steps=5", "params=" + out + "_p", "loss_log=" + out + ".csv",
                                     "overlap=" + mode, "bucket_mb=0.004"}),
                             dir_.path, "ov_" + mode);
  }
  const std::string on = dir_.path + "/ov_on", off = dir_.path + "/ov_off";
  EXPECT_EQ(Slurp(on + ".csv"), Slurp(off + ".csv"));
  EXPECT_FALSE(Slurp(on + ".csv").empty());
  auto a0 = LoadParams(on + "_p.rank0"), a1 = LoadParams(on + "_p.rank1"), b0 = LoadParams(off + "_p.rank0");
  ASSERT_EQ(a0.size(), b0.size());
  for (size_t k = 0; k < a0.size(); ++k) {
    EXPECT_TRUE(torch::equal(a0[k], b0[k])) << "parameter " << k << ": overlap on vs off";
    EXPECT_TRUE(torch::equal(a0[k], a1[k])) << "parameter " << k << ": rank 0 vs rank 1 (overlap on)";
  }
  std::printf("overlap on vs off, 2 Gloo ranks, 5 steps: loss logs and parameters bit-identical\n"
              "  on:  %s\n  off: %s\n", TimingLine(logs["on"]).c_str(), TimingLine(logs["off"]).c_str());
  EXPECT_NE(logs["on"].find("issued during backward"), std::string::npos) << logs["on"];
  EXPECT_EQ(logs["on"].find(", 0 issued during backward"), std::string::npos) << "no overlap:\n" << logs["on"];
  EXPECT_NE(logs["off"].find(", 0 issued during backward (overlap off)"), std::string::npos) << logs["off"];
}

TEST_F(Distributed2, OverlapWithOneRankSkippingBackward) {
  // Rank 0's loss is NaN at step 2: it skips backward (no hooks fire) and issues every bucket from Finish(),
  // while rank 1 issues them from its hooks; both must agree on the collectives and skip the step.
  std::map<std::string, std::string> csv;
  for (const std::string mode : {"on", "off"}) {
    const std::string out = dir_.path + "/nan_" + mode;
    RunTwoRanks(Worker({"out=" + out, "steps=4", "params=" + out + "_p", "loss_log=" + out + ".csv",
                        "overlap=" + mode, "bucket_mb=0.004", "inject_nan=2"}),
                dir_.path, "nan_" + mode);
    csv[mode] = Slurp(out + ".csv");
  }
  EXPECT_EQ(csv["on"], csv["off"]);
  EXPECT_NE(csv["on"].find(",1\n"), std::string::npos) << "the NaN step is marked skipped:\n" << csv["on"];
  auto a0 = LoadParams(dir_.path + "/nan_on_p.rank0"), a1 = LoadParams(dir_.path + "/nan_on_p.rank1");
  auto b0 = LoadParams(dir_.path + "/nan_off_p.rank0");
  for (size_t k = 0; k < a0.size(); ++k) {
    EXPECT_TRUE(torch::equal(a0[k], a1[k])) << "parameter " << k;
    EXPECT_TRUE(torch::equal(a0[k], b0[k])) << "parameter " << k;
  }
}

// GradientSync in-process on a one-rank Gloo group (explicit backend with WORLD_SIZE=1 builds a real group): the
// hooks issue buckets during backward, and the result equals plain autograd and the post-backward sync.
TEST(GradientSync, HooksIssueBucketsDuringBackwardOnOneRankGloo) {
  const std::string port = std::to_string(FreePort());
  ::setenv("WORLD_SIZE", "1", 1), ::setenv("RANK", "0", 1), ::setenv("LOCAL_RANK", "0", 1);
  ::setenv("MASTER_ADDR", "127.0.0.1", 1), ::setenv("MASTER_PORT", port.c_str(), 1);
  DistributedOptions dopt;
  dopt.backend = "gloo";
  dopt.timeout_s = 30;
  std::unique_ptr<Distributed> dist = Distributed::FromEnv(dopt, c10::Device(c10::kCPU));
  for (const char* v : {"WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"}) ::unsetenv(v);
  ASSERT_EQ(dist->backend(), "gloo");
  torch::manual_seed(3);
  torch::nn::Sequential net(torch::nn::Linear(8, 32), torch::nn::Tanh(), torch::nn::Linear(32, 32),
                            torch::nn::Tanh(), torch::nn::Linear(32, 4));
  torch::nn::Linear unused(3, 3);  // never in the graph: its gradient must come out as zeros
  std::vector<at::Tensor> params = net->parameters();
  for (auto& p : unused->parameters()) params.push_back(p);
  const at::Tensor x = torch::randn({5, 8});
  auto grads = [&](int mode) {  // 0 plain autograd, 1 post-backward sync, 2 overlapped sync
    for (auto& p : params) p.mutable_grad() = at::Tensor();
    std::unique_ptr<GradientSync> sync;
    if (mode > 0) sync = std::make_unique<GradientSync>(*dist, params, /*bucket_bytes=*/1024, mode == 2);
    const at::Tensor loss = net->forward(x).pow(2).sum();
    if (sync) sync->Arm(loss);
    loss.backward();
    size_t in_hooks = 0;
    if (sync) {
      sync->Finish();
      in_hooks = sync->issued_during_backward();
      std::printf("mode %d: %zu buckets, %zu issued during backward\n", mode, sync->num_buckets(), in_hooks);
      EXPECT_GT(sync->num_buckets(), 3u);
      if (mode == 2) EXPECT_GE(in_hooks, 3u);
      if (mode == 1) EXPECT_EQ(in_hooks, 0u);
    }
    std::vector<at::Tensor> g;
    for (auto& p : params) g.push_back(p.grad().defined() ? p.grad().clone() : at::Tensor());
    return g;
  };
  const auto plain = grads(0), post = grads(1), over = grads(2);
  for (size_t k = 0; k < params.size(); ++k) {
    ASSERT_TRUE(post[k].defined() && over[k].defined()) << "parameter " << k;
    if (plain[k].defined()) {
      EXPECT_TRUE(torch::equal(plain[k], post[k])) << "parameter " << k;
    } else {
      EXPECT_EQ(post[k].abs().max().item<double>(), 0.0) << "parameter " << k;
    }
    EXPECT_TRUE(torch::equal(post[k], over[k])) << "parameter " << k;
  }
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
