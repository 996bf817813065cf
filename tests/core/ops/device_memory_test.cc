// The memory probes (core/ops/device_memory.h) against what the test itself allocates: the CPU peak resident set
// rises by a touched 96 MiB buffer after a reset; on a CUDA build with a GPU the allocator's counters move by
// exactly a tensor's bytes and /metrics shows the d3flow_gpu_* series with the device's name.
#include "core/ops/device_memory.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstring>
#include <vector>

#include "common/metrics.h"

namespace d3flow {
namespace {

TEST(DeviceMemory, CpuPeakFollowsATouchedBuffer) {
  const c10::Device cpu(c10::kCPU);
  ops::ResetPeakMemory(cpu);
  const int64_t before = ops::PeakMemoryBytes(cpu);
  ASSERT_GT(before, 0) << "VmHWM unreadable";
  EXPECT_GE(before, ops::CurrentMemoryBytes(cpu) - (1 << 20));
  constexpr size_t kBytes = 96u << 20;
  std::vector<char> buf(kBytes);
  std::memset(buf.data(), 1, kBytes);  // resident, not only reserved
  const int64_t after = ops::PeakMemoryBytes(cpu);
  EXPECT_GE(after - before, int64_t(kBytes) * 9 / 10) << "peak " << before << " -> " << after;
  EXPECT_EQ(buf[kBytes / 2], 1);
}

TEST(DeviceMemory, NoGpuMeansNoGpuSeries) {
  if (ops::CudaMemoryStatsBuilt() && torch::cuda::is_available()) GTEST_SKIP() << "a GPU is visible";
  metrics::Registry reg;
  EXPECT_FALSE(ops::RegisterGpuMetrics(&reg, 0));
  EXPECT_EQ(reg.Render().find("d3flow_gpu_"), std::string::npos);
  EXPECT_EQ(ops::CudaDeviceName(0), "");
  EXPECT_EQ(ops::CudaMemory(0).allocated, 0);
}

TEST(DeviceMemory, CudaCountersMoveByATensor) {
  if (!ops::CudaMemoryStatsBuilt() || !torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device";
  const c10::Device gpu(c10::kCUDA, 0);
  metrics::Registry reg;
  ASSERT_TRUE(ops::RegisterGpuMetrics(&reg, 0));
  const std::string name = ops::CudaDeviceName(0);
  EXPECT_FALSE(name.empty());
  ops::ResetPeakMemory(gpu);
  const ops::CudaMemoryStats s0 = ops::CudaMemory(0);
  constexpr int64_t kFloats = 16 << 20;  // 64 MiB
  {
    at::Tensor t = torch::ones({kFloats}, torch::TensorOptions().device(gpu));
    const ops::CudaMemoryStats s1 = ops::CudaMemory(0);
    EXPECT_EQ(s1.allocated - s0.allocated, kFloats * 4);
    EXPECT_GE(s1.reserved, s1.allocated);
    EXPECT_EQ(ops::CurrentMemoryBytes(gpu), s1.allocated);
    const std::string text = reg.Render();
    EXPECT_NE(text.find("d3flow_gpu_info{device=\"0\",name=\"" + name + "\"} 1"), std::string::npos) << text;
    EXPECT_NE(text.find("d3flow_gpu_memory_allocated_bytes{device=\"0\"} " + std::to_string(s1.allocated)),
              std::string::npos)
        << text;
    EXPECT_NE(text.find("d3flow_gpu_memory_reserved_bytes{device=\"0\"}"), std::string::npos);
  }
  const ops::CudaMemoryStats s2 = ops::CudaMemory(0);
  EXPECT_EQ(s2.allocated, s0.allocated);
  EXPECT_GE(s2.allocated_peak - s0.allocated, kFloats * 4);
  EXPECT_EQ(ops::PeakMemoryBytes(gpu), s2.allocated_peak);
}

}  // namespace
}  // namespace d3flow
