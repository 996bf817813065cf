// The SLAM's stage timers (core/slam/profile.h): nesting names, inclusive times against a sleeping workload,
// call counts, nothing recorded when off, and per-thread stacks.
#include "core/slam/profile.h"

#include <gtest/gtest.h>

#include <chrono>
#include <map>
#include <thread>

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

}  // namespace
}  // namespace slam
}  // namespace d3flow
