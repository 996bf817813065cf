// Out of memory in the product runner: the job fails with RESOURCE_EXHAUSTED (naming the job, the device, what the
// allocation asked for and what to change) and the next job on the same server succeeds. On CPU, with real
// errors: a keyframe buffer too large for any address space makes LibTorch's CPU allocator fail inside the SLAM
// (no injection); the CUDA allocator's error type (c10::OutOfMemoryError, thrown the way the allocator throws it)
// and the plain c10::Error of older allocators are injected from inside the SLAM's run through the progress
// callback. The classification itself (ops::IsOutOfMemory) against a real failed allocation.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/ops/device_memory.h"
#include "server/slam_job_runner.h"
#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

std::shared_ptr<SlamJobRunner> OracleRunner() {
  return std::make_shared<SlamJobRunner>(std::map<std::string, std::string>{{"oracle", "1"}, {"device", "cpu"}});
}

SubmitSpec Rgbd() {
  SubmitSpec spec;
  spec.mode = slam::Mode::kRgbd;  // the oracle needs depth
  return spec;
}

void ExpectOutOfMemory(const JobSnapshot& s, const std::vector<std::string>& parts) {
  EXPECT_EQ(s.state, JobState::kFailed);
  EXPECT_EQ(s.error_code, "RESOURCE_EXHAUSTED") << s.error_message;
  for (const std::string& part : parts) {
    EXPECT_NE(s.error_message.find(part), std::string::npos) << "'" << s.error_message << "' lacks '" << part << "'";
  }
  std::printf("%s: %s\n", s.error_code.c_str(), s.error_message.c_str());
}

TEST(SlamOomTest, CpuAllocatorErrorIsOutOfMemory) {
  try {
    (void)torch::empty({int64_t(1) << 50}, torch::kUInt8);  // 1 PiB: more than any address space
    FAIL() << "a 1 PiB allocation succeeded";
  } catch (const c10::Error& e) {
    EXPECT_TRUE(ops::IsOutOfMemory(e)) << e.msg();
    EXPECT_EQ(ops::OutOfMemoryRequest(e.msg()), "1125899906842624 bytes (1048576.00 GiB)") << e.msg();
  }
  try {
    TORCH_CHECK(false, "shape mismatch");
  } catch (const c10::Error& e) {
    EXPECT_FALSE(ops::IsOutOfMemory(e));
  }
  EXPECT_EQ(ops::OutOfMemoryRequest("CUDA out of memory. Tried to allocate 20.00 MiB (GPU 0; 7.93 GiB total)"),
            "20.00 MiB");
  EXPECT_EQ(ops::OutOfMemoryRequest("CUDA out of memory. Tried to allocate 2.00 GiB. GPU 0 has a total capacity"),
            "2.00 GiB");
  EXPECT_EQ(ops::OutOfMemoryRequest("no size here"), "");
  ops::EmptyCudaCache();  // no-op without CUDA; must not throw
}

// The real allocator inside the real SLAM: max_keyframes = 1e13 slots preallocate 2.8e14 bytes of poses alone
// (1e13 + filler_batch slots x 7 floats).
TEST(SlamOomTest, RealAllocationFailureFailsTheJobAndTheServerKeepsServing) {
  TestServer ts(LoopbackOptions(), OracleRunner());
  EvaluationClient client(ts.client_options());
  const data::Sequence seq = SynthSequence(8, 128, 96, 1, 3);
  SubmitSpec huge = Rgbd();
  huge.options["max_keyframes"] = "10000000000000";
  const JobSnapshot a = client.Watch(client.Submit(seq, huge).id, false);
  ExpectOutOfMemory(a, {"job " + a.id + " ran out of memory on cpu", "(asked for 2800000000004",
                        "--workers", "max_keyframes", "height/width"});
  const JobSnapshot b = client.Watch(client.Submit(seq, Rgbd()).id, false);
  EXPECT_EQ(b.state, JobState::kSucceeded) << b.error_code << ": " << b.error_message;
  EXPECT_EQ(client.Result(b.id).trajectory.size(), 8u);
}

// Wraps the product runner; its first job gets an out-of-memory error thrown from inside eval::RunSequence (the
// SLAM's first progress report) -- the CUDA caching allocator's type, or (plain = true) a plain c10::Error with
// the allocator's text.
class OomOnceRunner : public JobRunner {
 public:
  explicit OomOnceRunner(bool plain) : plain_(plain), inner_(OracleRunner()) {}
  std::string Name() const override { return inner_->Name(); }
  bool Ready(std::string* why) const override { return inner_->Ready(why); }
  JobOutcome Run(const JobSpec& job, const ProgressFn& progress, const std::atomic<bool>& cancel) override {
    if (thrown_.exchange(true)) return inner_->Run(job, progress, cancel);
    return inner_->Run(job, [this](const JobProgress&) {
      constexpr const char* kText = "CUDA out of memory. Tried to allocate 2.00 GiB (GPU 0; 79.11 GiB total capacity; "
                                    "76.50 GiB already allocated; 1.06 GiB free; 77.20 GiB reserved in total)";
      if (plain_) TORCH_CHECK(false, kText);
      TORCH_CHECK_WITH(OutOfMemoryError, false, kText);
    }, cancel);
  }

 private:
  bool plain_;
  std::shared_ptr<SlamJobRunner> inner_;
  std::atomic<bool> thrown_{false};
};

class SlamOomInjected : public ::testing::TestWithParam<bool> {};

TEST_P(SlamOomInjected, FailsTheJobAndTheNextOneRuns) {
  TestServer ts(LoopbackOptions(), std::make_shared<OomOnceRunner>(GetParam()));
  EvaluationClient client(ts.client_options());
  const data::Sequence seq = SynthSequence(8, 128, 96, 1, 3);
  const JobSnapshot a = client.Watch(client.Submit(seq, Rgbd()).id, false);
  ExpectOutOfMemory(a, {"job " + a.id + " ran out of memory on cpu (asked for 2.00 GiB): CUDA out of memory.",
                        "--workers", "max_keyframes", "height/width"});
  const JobSnapshot b = client.Watch(client.Submit(seq, Rgbd()).id, false);
  EXPECT_EQ(b.state, JobState::kSucceeded) << b.error_code << ": " << b.error_message;
  EXPECT_EQ(client.Health(), "SERVING");
}

INSTANTIATE_TEST_SUITE_P(ErrorType, SlamOomInjected, ::testing::Values(false, true),
                         [](const ::testing::TestParamInfo<bool>& i) {
                           return std::string(i.param ? "PlainC10Error" : "OutOfMemoryError");
                         });

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
