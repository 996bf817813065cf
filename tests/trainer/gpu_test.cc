// GPU tests (ctest label cuda; skipped without a CUDA device). Nccl.*: real `d3flow train` processes launched
// with torchrun's environment -- static (MASTER_ADDR/PORT, RANK, WORLD_SIZE, LOCAL_RANK) and the agent-store
// variant (TORCHELASTIC_USE_AGENT_STORE=True against a store this test hosts, as torchrun's agent does) -- on
// NCCL with --amp bf16, on a synthetic shard the test writes: the log names the NCCL backend, losses are finite,
// a checkpoint is written and --resume auto continues from it. World size 1 with --backend nccl: NCCL refuses
// two ranks on one GPU, and an explicit backend makes a one-rank job build a real process group (every
// gradient bucket and control value goes through ProcessGroupNCCL). AmpCuda.*: one bf16 step's loss is finite
// and close to fp32's.
#include <execinfo.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "tests/trainer/spawn_util.h"
#include "tests/trainer/train_test_util.h"
#include "trainer/checkpoint.h"

namespace d3flow {
namespace train {
namespace {

using testing::FreePort;
using testing::ScratchDir;
using testing::Slurp;
using testing::Spawn;
using testing::WaitFor;

// A crash of this process (not of a spawned rank) prints its stack to stderr before the default action, so a
// GPU machine without gdb still says where it happened.
void PrintStackAndReraise(int sig) {
  void* frames[64];
  const int n = ::backtrace(frames, 64);
  const char msg[] = "\n*** gpu_test: fatal signal, stack:\n";
  (void)!::write(2, msg, sizeof(msg) - 1);
  ::backtrace_symbols_fd(frames, n, 2);
  ::signal(sig, SIG_DFL);
  ::raise(sig);
}
const bool kStackOnCrash = [] {
  ::signal(SIGSEGV, PrintStackAndReraise);
  ::signal(SIGABRT, PrintStackAndReraise);
  ::signal(SIGBUS, PrintStackAndReraise);
  return true;
}();

// Total losses (2nd column) of a loss log CSV (step,total,<terms>,lr,nonfinite).
std::vector<double> Totals(const std::string& csv) {
  std::vector<double> out;
  std::istringstream in(csv);
  std::string line;
  while (std::getline(in, line)) {
    const size_t a = line.find(','), b = line.find(',', a + 1);
    if (a == std::string::npos) continue;
    out.push_back(std::stod(line.substr(a + 1, b - a - 1)));
  }
  return out;
}

class Nccl : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
    shard_ = dir_.path + "/s.h5";
    testing::WriteSynthShard(shard_, {});
  }
  // d3flow train on the GPU: NCCL, bf16, a small D3FlowNet (or the tiny model when net is not built).
  std::vector<std::string> Train(const std::string& out, int steps, const std::vector<std::string>& extra) {
    std::vector<std::string> a{D3FLOW_CLI, "train", "--shard", shard_, "--output", out, "--device", "cuda",
                               "--backend", "nccl", "--amp", "bf16", "--steps", std::to_string(steps),
                               "--model", HaveD3FlowNet() ? "d3flow" : "tiny", "--iters", "2", "--frames", "4",
                               "--lr", "1e-4", "--pct-start", "0.2", "--dist-timeout", "120",
                               "--loss-log", out + ".csv", "--no-progress", "--metrics-port", "-1"};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  }
  int Run(const std::vector<std::string>& argv, const std::vector<std::string>& env, const std::string& log) {
    return WaitFor(Spawn(argv, env, log), 300);
  }
  ScratchDir dir_{"gpu"};
  std::string shard_;
};

TEST_F(Nccl, TorchrunEnvironmentBf16CheckpointAndResume) {
  auto env = [] {  // a fresh port per launch (rank 0 hosts the TCPStore)
    return std::vector<std::string>{"RANK=0", "WORLD_SIZE=1", "LOCAL_RANK=0", "MASTER_ADDR=127.0.0.1",
                                    "MASTER_PORT=" + std::to_string(FreePort())};
  };
  const std::string out = dir_.path + "/run", log_a = dir_.path + "/a.log", log_b = dir_.path + "/b.log";
  // Stop after 3 of 6 steps (checkpoint), then resume to 6.
  ASSERT_EQ(Run(Train(out, 6, {"--stop-after", "3"}), env(), log_a), 0) << Slurp(log_a);
  const std::string a = Slurp(log_a);
  EXPECT_NE(a.find("distributed: nccl rank 0/1"), std::string::npos) << a;
  EXPECT_NE(a.find("backend nccl, amp bf16"), std::string::npos) << a;
  EXPECT_NE(a.find("trained steps 0..3"), std::string::npos) << a;
  EXPECT_TRUE(std::filesystem::exists(CheckpointPath(out, 3))) << a;
  std::vector<double> la = Totals(Slurp(out + ".csv"));
  ASSERT_EQ(la.size(), 3u) << Slurp(out + ".csv");
  for (double v : la) EXPECT_TRUE(std::isfinite(v)) << v;

  ASSERT_EQ(Run(Train(out, 6, {"--resume", "auto"}), env(), log_b), 0) << Slurp(log_b);
  const std::string b = Slurp(log_b);
  EXPECT_NE(b.find("distributed: nccl rank 0/1"), std::string::npos) << b;
  EXPECT_NE(b.find("trained steps 3..6"), std::string::npos) << b;
  EXPECT_TRUE(std::filesystem::exists(CheckpointPath(out, 6))) << b;
  std::vector<double> lb = Totals(Slurp(out + ".csv"));  // appended on resume
  ASSERT_EQ(lb.size(), 6u) << Slurp(out + ".csv");
  for (double v : lb) EXPECT_TRUE(std::isfinite(v)) << v;
  std::printf("nccl (torchrun env, bf16): losses");
  for (double v : lb) std::printf(" %.4f", v);
  std::printf("\n%s", b.substr(b.find("trained steps")).c_str());
}

TEST_F(Nccl, AgentStoreRendezvous) {
  const int port = FreePort();
  StoreServer agent(port, 120);  // torchrun's elastic agent hosts the store; ranks are clients
  const std::vector<std::string> env{"RANK=0",
                                     "WORLD_SIZE=1",
                                     "LOCAL_RANK=0",
                                     "MASTER_ADDR=127.0.0.1",
                                     "MASTER_PORT=" + std::to_string(agent.port()),
                                     "TORCHELASTIC_USE_AGENT_STORE=True",
                                     "TORCHELASTIC_RESTART_COUNT=0"};
  const std::string out = dir_.path + "/agent", log = dir_.path + "/agent.log";
  ASSERT_EQ(Run(Train(out, 2, {"--overlap-allreduce", "off"}), env, log), 0) << Slurp(log);
  const std::string text = Slurp(log);
  EXPECT_NE(text.find("distributed: nccl rank 0/1"), std::string::npos) << text;
  EXPECT_TRUE(std::filesystem::exists(CheckpointPath(out, 2))) << text;
  std::vector<double> l = Totals(Slurp(out + ".csv"));
  ASSERT_EQ(l.size(), 2u);
  for (double v : l) EXPECT_TRUE(std::isfinite(v)) << v;
}

TEST(AmpCuda, Bf16StepIsFiniteAndCloseToFp32) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  ScratchDir dir("amp_cuda");
  const std::string shard = dir.path + "/s.h5";
  testing::WriteSynthShard(shard, {});
  std::vector<std::string> models{"tiny"};
  if (HaveD3FlowNet()) models.push_back("d3flow");
  for (const auto& model : models) {
    const auto l = testing::OneStepLossFp32VsBf16(shard, dir.path + "/" + model, "cuda", model);
    std::printf("amp (cuda, %s): step-0 loss fp32 %.6f, bf16 %.6f, rel. diff %.2e\n", model.c_str(), l.first,
                l.second, std::abs(l.second - l.first) / std::abs(l.first));
    EXPECT_TRUE(std::isfinite(l.first)) << model;
    EXPECT_TRUE(std::isfinite(l.second)) << model;
    EXPECT_NEAR(l.second, l.first, 0.05 * std::abs(l.first)) << model;
  }
}

}  // namespace
}  // namespace train
}  // namespace d3flow
