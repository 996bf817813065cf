// The SLAM's stage timers (core/slam/profile.h): nesting names, inclusive times against a sleeping workload,
// call counts, nothing recorded when off, and per-thread stacks.
#include "core/slam/profile.h"

#include <gtest/gtest.h>

#include <chrono>
#include <map>
#include <thread>

#include <torch/cuda.h>
#include <torch/torch.h>

namespace d3flow {
namespace slam {
namespace {

void SleepMs(int ms) { std::this_thread::sleep_for(std::chrono::milliseconds(ms)); }

std::map<std::string, profile::StageTime> ByName() {
  std::map<std::string, profile::StageTime> m;
  for (const auto& s : profile::Snapshot()) m[s.stage] = s;
  return m;
}

TEST(Profile, OffRecordsNothing) {
  profile::Disable();
  profile::Reset();
  {
    D3FLOW_PROFILE("a");
    SleepMs(1);
  }
  EXPECT_TRUE(profile::Snapshot().empty());
}

TEST(Profile, NestedScopesAreInclusiveAndCounted) {
  profile::Reset();
  profile::Enable(false);
  for (int k = 0; k < 3; ++k) {
    D3FLOW_PROFILE("outer");
    SleepMs(10);
    {
      D3FLOW_PROFILE("inner");
      SleepMs(20);
    }
    D3FLOW_PROFILE("second");  // until the end of the iteration
    SleepMs(5);
  }
  profile::Disable();
  auto m = ByName();
  ASSERT_EQ(m.size(), 3u);
  ASSERT_TRUE(m.count("outer") && m.count("outer/inner") && m.count("outer/second"));
  EXPECT_EQ(m["outer"].calls, 3);
  EXPECT_EQ(m["outer/inner"].calls, 3);
  EXPECT_GE(m["outer/inner"].seconds, 0.060);
  EXPECT_GE(m["outer/second"].seconds, 0.015);
  EXPECT_GE(m["outer"].seconds, m["outer/inner"].seconds + m["outer/second"].seconds + 0.030 - 1e-3);
  EXPECT_LT(m["outer"].seconds, 1.0);  // sleeps of 105 ms in all; generous for a loaded machine
  // Order of first use.
  const auto v = profile::Snapshot();
  EXPECT_EQ(v[0].stage, "outer/inner");  // the first scope to close
}

TEST(Profile, ThreadsKeepTheirOwnStacks) {
  profile::Reset();
  profile::Enable(false);
  std::thread t([] {
    D3FLOW_PROFILE("worker");
    SleepMs(2);
  });
  {
    D3FLOW_PROFILE("main");
    t.join();
  }
  profile::Disable();
  auto m = ByName();
  EXPECT_TRUE(m.count("worker")) << "a scope on another thread must not nest under this thread's";
  EXPECT_TRUE(m.count("main"));
  EXPECT_FALSE(m.count("main/worker"));
}

// The op counter against a known count: n additions and one scalar read per iteration inside the stage; ops
// outside every stage are not counted; CPU tensors make no host synchronisation.
TEST(Profile, CountsDispatcherOpsPerStage) {
  profile::Reset();
  profile::Enable(false);
  auto x = torch::ones({4});
  (void)(x + x);  // outside any stage
  for (int k = 0; k < 2; ++k) {
    D3FLOW_PROFILE("adds");
    for (int i = 0; i < 5; ++i) x = at::add(x, x);
  }
  {
    D3FLOW_PROFILE("read");
    (void)x.sum().item<double>();
  }
  profile::Disable();
  {
    D3FLOW_PROFILE("off");
    (void)(x + x);
  }
  auto m = ByName();
  ASSERT_TRUE(m.count("adds") && m.count("read"));
  EXPECT_FALSE(m.count("off"));
  EXPECT_EQ(m["adds"].calls, 2);
  EXPECT_EQ(m["adds"].ops, 10);  // at::add is one dispatcher op (its kernel calls no other op through it)
  EXPECT_GE(m["read"].ops, 2);   // sum, item (-> _local_scalar_dense)
  EXPECT_EQ(m["adds"].host_syncs, 0);
  EXPECT_EQ(m["read"].host_syncs, 0);  // a CPU tensor's scalar read waits for nothing
}

// Where the syncs come from: with host tensors counted as the device's, a scalar read inside a stage is one sync
// whose op chain names the op that made it (item -> _local_scalar_dense), listed under the innermost stage only; an
// unpinned copy is one too; Reset clears the list.
TEST(Profile, SyncSourcesNameTheOpChainAndTheInnermostStage) {
  profile::Reset();
  profile::CountHostAsDeviceForTesting(true);
  profile::Enable(false);
  auto x = torch::ones({4});
  {
    D3FLOW_PROFILE("outer");
    (void)x.sum().item<double>();
    {
      D3FLOW_PROFILE("inner");
      for (int k = 0; k < 3; ++k) (void)x.max().item<float>();
    }
  }
  profile::Disable();
  profile::CountHostAsDeviceForTesting(false);
  auto m = ByName();
  EXPECT_EQ(m["outer/inner"].host_syncs, 3);
  EXPECT_EQ(m["outer"].host_syncs, 4);  // inclusive, as the table
  const auto src = profile::SyncSources();
  ASSERT_EQ(src.size(), 2u);
  std::map<std::string, profile::SyncSource> by_stage;
  for (const auto& s : src) by_stage[s.stage] = s;
  ASSERT_TRUE(by_stage.count("outer") && by_stage.count("outer/inner"));
  EXPECT_EQ(by_stage["outer"].count, 1);  // exclusive: the inner stage's three are not here
  EXPECT_EQ(by_stage["outer/inner"].count, 3);
  EXPECT_EQ(by_stage["outer"].ops, "aten::item>aten::_local_scalar_dense");
  EXPECT_EQ(by_stage["outer/inner"].ops, "aten::item>aten::_local_scalar_dense");
  profile::Reset();
  EXPECT_TRUE(profile::SyncSources().empty());
  // Without the testing switch, host tensors make no syncs and no sources.
  profile::Enable(false);
  {
    D3FLOW_PROFILE("host");
    (void)x.sum().item<double>();
  }
  profile::Disable();
  EXPECT_TRUE(profile::SyncSources().empty());
}

TEST(Profile, PeakMemoryPerStageIsZeroWithoutTracking) {
  profile::Reset();
  profile::Enable(false);  // no memory device
  {
    D3FLOW_PROFILE("alloc");
    auto big = torch::ones({1 << 20});
    (void)big.sum();
  }
  profile::Disable();
  EXPECT_EQ(ByName()["alloc"].peak_bytes, 0);
}

#ifdef D3FLOW_TEST_CUDA
TEST(Profile, PeakCudaMemoryPerStageNestsAndResets) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (runs with ctest -L cuda on a GPU)";
  const auto cuda = torch::TensorOptions().device(torch::kCUDA).dtype(torch::kFloat);
  const int64_t mib = 1 << 20;
  profile::Reset();
  profile::Enable(true, 0);
  for (int k = 0; k < 2; ++k) {
    D3FLOW_PROFILE("outer");
    {
      D3FLOW_PROFILE("big");
      auto t = torch::ones({64 * mib / 4}, cuda);  // 64 MiB, freed at the end of the scope
      (void)t.sum();
    }
    {
      D3FLOW_PROFILE("small");  // after "big": its peak must not include big's 64 MiB
      auto t = torch::ones({mib / 4}, cuda);
      (void)t.sum();
    }
  }
  profile::Disable();
  auto m = ByName();
  EXPECT_GE(m["outer/big"].peak_bytes, 64 * mib);
  EXPECT_LT(m["outer/small"].peak_bytes, 32 * mib);
  EXPECT_GE(m["outer/small"].peak_bytes, mib);
  EXPECT_GE(m["outer"].peak_bytes, m["outer/big"].peak_bytes);  // a stage's peak includes its children's
}
#endif

}  // namespace
}  // namespace slam
}  // namespace d3flow
