// SlamOptions::net_dtype / channels_last end to end (issue 18): the SLAM with the bundled weights (models/
// d3flow_h200_run16a.pt) on a tiny synthetic sequence, the network converted once to a 16-bit dtype (not autocast)
// against float32. The geometry stays float32, so only the network's rounding differs: the runs keep their frame
// count and the ATE stays within 25 % of float32's (bfloat16 keeps 8 bits of mantissa) -- and the operator's
// parameters are really converted. Built twice: the CPU run (bfloat16; float16 and channels-last are refused there)
// and, with D3FLOW_TEST_CUDA, on a GPU (float16 channels-last and bfloat16; label cuda, skipped without one).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "common/error.h"
#include "core/slam/net_operator.h"
#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

const char* const kDevice = testing::kTwinDevice;

SequenceRun RunTiny(const std::string& dtype, bool channels_last, const data::SynthOptions& so) {
  SlamRunOptions o = testing::TinyNetRun(slam::Mode::kMono, kDevice);
  o.slam.net_dtype = dtype;
  o.slam.channels_last = channels_last;
  return testing::RunAndReport(so, "net_dtype", o, "net dtype " + dtype + (channels_last ? " channels-last" : ""));
}

void ExpectClose(const SequenceRun& got, const SequenceRun& ref) {
  ASSERT_TRUE(ref.evaluated) << ref.note;
  ASSERT_TRUE(got.evaluated) << got.note;
  ASSERT_EQ(got.estimate.size(), ref.estimate.size());
  EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 0.25 * ref.ate_rmse + 1e-4);
}

TEST(SlamNetDtype, SixteenBitNetworkAgreesWithFloat32) {
#ifdef D3FLOW_TEST_CUDA
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
#endif
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
  const SequenceRun ref = RunTiny("float32", false, so);
  ExpectClose(RunTiny("bfloat16", false, so), ref);
#ifdef D3FLOW_TEST_CUDA
  ExpectClose(RunTiny("float16", true, so), ref);
  ExpectClose(RunTiny("float32", true, so), ref);
#endif
}

TEST(SlamNetDtype, OperatorConvertsItsParameters) {
#ifdef D3FLOW_TEST_CUDA
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
#endif
  auto op = std::make_shared<slam::NetUpdateOperator>(net::D3FlowNet(net::D3FlowNetOptions{}), false, kDevice);
  EXPECT_EQ(op->net_dtype(), at::kFloat);
  op->SetNetDtype("bfloat16", false);
  EXPECT_EQ(op->net_dtype(), at::kBFloat16);
  for (const auto& p : op->network()->parameters()) ASSERT_EQ(p.scalar_type(), at::kBFloat16);
#ifdef D3FLOW_TEST_CUDA
  op->SetNetDtype("float16", true);
  int conv = 0;
  for (const auto& p : op->network()->parameters()) {
    ASSERT_EQ(p.scalar_type(), at::kHalf);
    if (p.dim() == 4) {
      ++conv;
      EXPECT_TRUE(p.is_contiguous(at::MemoryFormat::ChannelsLast));
    }
  }
  EXPECT_GT(conv, 10);
#else
  try {
    op->SetNetDtype("float16", false);
    FAIL() << "float16 accepted on the CPU";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::net_dtype"), std::string::npos) << e.what();
  }
  try {
    op->SetNetDtype("float32", true);
    FAIL() << "channels-last accepted on the CPU";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::channels_last"), std::string::npos) << e.what();
  }
#endif
}

TEST(SlamNetDtype, ValidateNamesTheField) {
  slam::SlamOptions s;
  s.net_dtype = "float8";
  try {
    s.Validate();
    FAIL() << "net_dtype float8 accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::net_dtype"), std::string::npos) << e.what();
  }
  s.net_dtype = "bfloat16";
  s.amp = "bf16";
  EXPECT_THROW(s.Validate(), InvalidArgument);  // a 16-bit network and autocast together
  s.amp = "off";
  s.device = "cpu";
  s.channels_last = true;
  EXPECT_THROW(s.Validate(), InvalidArgument);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
