// SlamOptions::encoder_graphs (issue 18): the encoder pass of each new frame and the motion filter's flow estimate
// through CUDA graphs (net::CallGraphCache, core/net/call_graphs.h). Built twice: on the CPU (the option's default,
// SlamOptions::Validate's refusal, the --encoder-graphs flag reaching SlamOptions, the CPU operator's refusal and the
// cache's eager path) and, with D3FLOW_TEST_CUDA, on a GPU (label cuda; skipped without one or in a build without
// CUDA): replayed encoder outputs and motion-filter magnitudes against eager ones for three different frames --
// including the first frame's outputs re-checked after two later replays, which catches a result that aliases the
// graph's static buffers -- in float32, bfloat16 and float16 channels-last, and the SLAM end to end with the option on
// vs off (the bundled weights, a tiny mono sequence).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "cli/slam_flags.h"
#include "common/error.h"
#include "core/geometry/pose.h"
#include "core/net/call_graphs.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/net_operator.h"
#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

const char* const kDevice = testing::kTwinDevice;

TEST(SlamEncoderGraphs, AutoByDefaultOnCudaWithoutAmpOnly) {
  slam::SlamOptions s;
  EXPECT_EQ(s.encoder_graphs, "auto");
  s.device = "cpu";
  EXPECT_FALSE(s.ResolvedEncoderGraphs());
  EXPECT_NO_THROW(s.Validate());  // auto is fine on the CPU: it resolves to off
  s.device = "cuda:0";
  EXPECT_TRUE(s.ResolvedEncoderGraphs());
  s.amp = "bf16";
  EXPECT_FALSE(s.ResolvedEncoderGraphs());  // autocast's cache would be captured: eager under amp
  s.amp = "off";
  s.encoder_graphs = "off";
  EXPECT_FALSE(s.ResolvedEncoderGraphs());
  s.device = "cpu";
  s.encoder_graphs = "on";
  EXPECT_TRUE(s.ResolvedEncoderGraphs());
  s.encoder_graphs = "sometimes";
  try {
    s.Validate();
    FAIL() << "encoder_graphs = sometimes accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::encoder_graphs"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("auto | on | off"), std::string::npos) << e.what();
  }
}

TEST(SlamEncoderGraphs, ValidateRefusesOnForTheCpu) {
  slam::SlamOptions s;
  s.encoder_graphs = "on";
  s.device = "cpu";
  try {
    s.Validate();
    FAIL() << "encoder_graphs accepted on the CPU";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::encoder_graphs"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--encoder-graphs off"), std::string::npos) << e.what();
  }
  s.device = "cuda";
  EXPECT_NO_THROW(s.Validate());  // the device string only (no GPU needed to validate)
}

TEST(SlamEncoderGraphs, CliFlagReachesSlamOptions) {
  auto parse = [](std::vector<std::string> args, slam::SlamOptions* s) {
    CLI::App app("test");
    cli::SlamSpeedFlags f;
    cli::AddSlamSpeedFlags(&app, &f, {"fused", "graphs", "ba"});
    std::reverse(args.begin(), args.end());  // CLI11's vector form takes the arguments last first
    app.parse(args);
    f.ApplyTo(s);
  };
  slam::SlamOptions s;
  s.encoder_graphs = "on";
  parse({}, &s);
  EXPECT_EQ(s.encoder_graphs, "auto");  // the flag's default
  parse({"--encoder-graphs", "on"}, &s);
  EXPECT_EQ(s.encoder_graphs, "on");
  EXPECT_FALSE(s.cuda_graphs);  // a flag of its own
  parse({"--encoder-graphs", "off", "--cuda-graphs", "on"}, &s);
  EXPECT_EQ(s.encoder_graphs, "off");
  EXPECT_TRUE(s.cuda_graphs);
  EXPECT_THROW(parse({"--encoder-graphs", "maybe"}, &s), CLI::ParseError);
}

#ifndef D3FLOW_TEST_CUDA
TEST(SlamEncoderGraphs, CpuOperatorRefusesAndCacheRunsEagerly) {
  slam::NetUpdateOperator op(net::D3FlowNet(net::D3FlowNetOptions{}), false, "cpu");
  EXPECT_FALSE(op.encoder_graphs());
  try {
    op.SetEncoderGraphs(true);
    FAIL() << "encoder graphs accepted on a CPU operator";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("SlamOptions::encoder_graphs"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(op.encoder_graphs());
  op.SetEncoderGraphs(false);
  EXPECT_EQ(op.encoder_graph_stats().replays + op.encoder_graph_stats().eager, 0);

  // The graph path's own functions (the normalisation made beforehand, the motion estimate from copies of the
  // buffer rows and the grid), run eagerly by the caches on the CPU: the eager path's numbers bit for bit.
  torch::manual_seed(3);
  net::D3FlowNet model(net::D3FlowNetOptions{});
  for (const std::string dtype : {"float32", "bfloat16"}) {
    SCOPED_TRACE(dtype);
    slam::NetUpdateOperator eager(model, false, "cpu"), graphed(model, false, "cpu");
    eager.SetNetDtype(dtype, false);
    graphed.SetNetDtype(dtype, false);
    graphed.SetEncoderGraphFunctionsForTest();
    slam::FrameBuffer buf(2, 4, 5, torch::TensorOptions().dtype(torch::kFloat), at::kFloat);
    auto frame = [](int64_t k) {
      slam::FrameInput f;
      f.index = k;
      f.image = torch::randint(0, 256, {3, 32, 40}, torch::kByte);
      return f;
    };
    const slam::EncodedFrame ref = eager.Encode(frame(0));
    eager.Store(ref, buf, buf.Append(0, 0.0));
    for (int64_t k = 1; k <= 3; ++k) {
      const slam::FrameInput f = frame(k);
      const slam::EncodedFrame a = graphed.Encode(f), b = eager.Encode(f);
      ASSERT_EQ(a.tensors.size(), b.tensors.size());
      for (size_t j = 0; j < a.tensors.size(); ++j) EXPECT_TRUE(a.tensors[j].equal(b.tensors[j])) << k << " " << j;
      EXPECT_EQ(graphed.MotionMagnitude(buf, 0, a), eager.MotionMagnitude(buf, 0, b)) << k;
    }
    EXPECT_EQ(graphed.encoder_graph_stats().eager, 3);
    EXPECT_EQ(graphed.motion_graph_stats().eager, 3);
    EXPECT_EQ(graphed.encoder_graph_stats().graphs, 0);
  }

  EXPECT_THROW(net::CallGraphCache("bad", -1), InvalidArgument);
  net::CallGraphCache cache("test");
  const std::vector<at::Tensor> in{torch::arange(6, torch::kFloat), torch::ones({6})};
  EXPECT_EQ(cache.EagerReason(in), "cpu");
  EXPECT_EQ(cache.EagerReason({}), "inputs");
  auto out = cache.Run(in, [](const std::vector<at::Tensor>& x) { return std::vector<at::Tensor>{x[0] * 2 + x[1]}; });
  ASSERT_EQ(out.size(), 1u);
  EXPECT_TRUE(out[0].equal(torch::arange(6, torch::kFloat) * 2 + 1));
  EXPECT_EQ(cache.stats().eager, 1);
  EXPECT_EQ(cache.stats().graphs, 0);
  EXPECT_EQ(cache.stats().replays, 0);
}
#endif

#ifdef D3FLOW_TEST_CUDA
// max |a - b| / max(1, max |b|) over the encoded frame's tensors.
double RelDiff(const slam::EncodedFrame& a, const slam::EncodedFrame& b) {
  EXPECT_EQ(a.tensors.size(), b.tensors.size());
  double worst = 0;
  for (size_t k = 0; k < a.tensors.size() && k < b.tensors.size(); ++k) {
    EXPECT_EQ(a.tensors[k].sizes(), b.tensors[k].sizes());
    EXPECT_EQ(a.tensors[k].scalar_type(), b.tensors[k].scalar_type());
    const double scale = std::max(1.0, b.tensors[k].abs().max().item<double>());
    worst = std::max(worst, (a.tensors[k] - b.tensors[k]).abs().max().item<double>() / scale);
  }
  return worst;
}

slam::FrameInput Frame(int64_t index, bool stereo) {
  slam::FrameInput f;
  f.index = index;
  f.timestamp = double(index);
  f.image = torch::randint(0, 256, {3, 120, 160}, torch::kByte);
  if (stereo) f.image_right = torch::randint(0, 256, {3, 120, 160}, torch::kByte);
  f.fx = f.fy = 100;
  f.cx = 80;
  f.cy = 60;
  return f;
}

TEST(SlamEncoderGraphs, ReplayedOutputsEqualEagerForThreeFrames) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
  if (!net::HaveCallGraphs()) GTEST_SKIP() << "built without CUDA (D3FLOW_WITH_CUDA)";
  struct Config {
    std::string dtype;
    bool channels_last, stereo;
    double tol;
  };
  for (const Config& c : {Config{"float32", false, false, 1e-5}, Config{"float32", false, true, 1e-5},
                          Config{"bfloat16", false, false, 1e-2}, Config{"float16", true, false, 1e-3}}) {
    SCOPED_TRACE(c.dtype + (c.channels_last ? " channels-last" : "") + (c.stereo ? " stereo" : " mono"));
    torch::manual_seed(7);
    net::D3FlowNet model(net::D3FlowNetOptions{});  // one module, both operators (the same weights)
    slam::NetUpdateOperator eager(model, c.stereo, kDevice), graphed(model, c.stereo, kDevice);
    eager.SetNetDtype(c.dtype, c.channels_last);
    graphed.SetNetDtype(c.dtype, c.channels_last);
    graphed.SetEncoderGraphs(true);
    ASSERT_TRUE(graphed.encoder_graphs());
    std::vector<slam::FrameInput> frames;
    for (int64_t k = 0; k < 4; ++k) frames.push_back(Frame(k, c.stereo));
    // The reference frame in a buffer of the SLAM's kind (features in float16 on CUDA).
    const auto fopts = torch::TensorOptions().dtype(torch::kFloat).device(torch::Device(kDevice));
    slam::FrameBuffer buf(4, 15, 20, fopts, at::kHalf);
    const slam::EncodedFrame ref = eager.Encode(frames[0]);
    eager.Store(ref, buf, buf.Append(0, 0.0));
    std::vector<slam::EncodedFrame> got, want;
    for (int64_t k = 1; k < 4; ++k) {
      got.push_back(graphed.Encode(frames[size_t(k)]));
      want.push_back(eager.Encode(frames[size_t(k)]));
      EXPECT_LE(RelDiff(got.back(), want.back()), c.tol) << "frame " << k;
      const double m_got = graphed.MotionMagnitude(buf, 0, got.back());
      const double m_want = eager.MotionMagnitude(buf, 0, want.back());
      std::printf("[encoder graphs] %s frame %lld: motion %.6f (graph) vs %.6f (eager)\n", c.dtype.c_str(),
                  (long long)k, m_got, m_want);
      EXPECT_NEAR(m_got, m_want, c.tol * 10 * std::max(1.0, std::abs(m_want))) << "frame " << k;
    }
    // The first replayed frame's features, after two later replays of the same graph: still its own (clones).
    EXPECT_LE(RelDiff(got[0], want[0]), c.tol);
    EXPECT_GT(RelDiff(got[0], got[1]), 1e-3);  // different frames, different features
    const net::CallGraphStats es = graphed.encoder_graph_stats(), ms = graphed.motion_graph_stats();
    EXPECT_EQ(es.graphs, 1);
    EXPECT_EQ(es.replays, 3);
    EXPECT_EQ(es.failures, 0);
    EXPECT_EQ(ms.graphs, 1);
    EXPECT_EQ(ms.replays, 3);
    EXPECT_EQ(ms.failures, 0);
  }
}


TEST(SlamEncoderGraphs, EndToEndMatchesEager) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (ctest -L cuda)";
  if (!net::HaveCallGraphs()) GTEST_SKIP() << "built without CUDA (D3FLOW_WITH_CUDA)";
  // 12 frames of 160x120 (a 20x15 grid): motion filter, warm-up, frontend, backend and filler run.
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
  auto run = [&](bool on) {
    SlamRunOptions o = testing::TinyNetRun(slam::Mode::kMono, kDevice);
    o.slam.encoder_graphs = on ? "on" : "off";
    return testing::RunAndReport(so, "encoder_graphs", o, on ? "encoder graphs on" : "encoder graphs off");
  };
  const SequenceRun ref = run(false), got = run(true);
  ASSERT_TRUE(ref.evaluated) << ref.note;
  ASSERT_TRUE(got.evaluated) << got.note;
  ASSERT_EQ(got.estimate.size(), ref.estimate.size());
  EXPECT_EQ(got.result.stats.keyframes, ref.result.stats.keyframes);
  EXPECT_EQ(got.result.passed_filter, ref.result.passed_filter);  // the same motion-filter decisions
  ASSERT_EQ(got.result.motion.size(), ref.result.motion.size());
  for (size_t k = 0; k < ref.result.motion.size(); ++k) {
    if (!std::isnan(ref.result.motion[k])) {
      EXPECT_NEAR(got.result.motion[k], ref.result.motion[k], 1e-4 * std::max(1.0, ref.result.motion[k])) << k;
    }
  }
  const double moved = testing::MaxCentreDistance(got.result, ref.result);
  std::printf("[encoder graphs] mono: ATE %.6f m vs eager %.6f m, camera centres up to %.3g m apart (path %.3f m)\n",
              got.ate_rmse, ref.ate_rmse, moved, ref.path_length);
  // The graphs replay the eager kernels on copies of the same inputs: only rounding may differ (and the
  // frontend's own float32 scatter-adds, which two eager runs already do not sum in the same order).
  EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 1e-3 * ref.ate_rmse + 1e-9);
  EXPECT_LE(moved, 1e-3 * ref.path_length);
}
#endif

}  // namespace
}  // namespace eval
}  // namespace d3flow
