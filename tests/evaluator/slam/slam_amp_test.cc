// SlamOptions::amp: the SLAM's network (encoders + update network) under autocast, the geometry in fp32.
//   - NetUpdateOperator under autocast against fp32 on the same frames and edges (random weights, the dynamic heads
//     not zeroed): every output and the per-edge state are float32 and close to fp32's, and not equal to them (so
//     autocast did run); the edge chunks under autocast give the unchunked outputs (GraphAgg's chunked sum).
//   - The SLAM end to end with the bundled weights (models/d3flow_h200_run16a.pt) on a tiny synthetic sequence:
//     the reduced-precision run completes and its ATE is within a bound of the fp32 run's.
//   - Bad values: SlamOptions::amp "fp8", fp16 on the CPU (Validate, NetUpdateOperator::SetAmp, RunSequence).
// Built twice: evaluator/slam_amp_test (CPU, bf16) and evaluator/slam_amp_cuda_test (D3FLOW_TEST_CUDA, label cuda:
// fp16 and bf16 on a GPU against fp32 on the same GPU; skipped without one).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <tuple>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "common/error.h"
#include "core/geometry/pose.h"
#include "core/geometry/projective.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/net_operator.h"
#include "tests/evaluator/slam/test_util.h"

namespace d3flow {
namespace eval {
namespace {

#ifdef D3FLOW_TEST_CUDA
const std::string kDevice = "cuda";
const std::vector<std::string> kAmps = {"fp16", "bf16"};
#define SKIP_WITHOUT_DEVICE() \
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device (runs with ctest -L cuda on a GPU)"
#else
const std::string kDevice = "cpu";
const std::vector<std::string> kAmps = {"bf16"};
#define SKIP_WITHOUT_DEVICE() (void)0
#endif

// What one operator run gives: the encoded features of every frame, then the outputs of two updates in a row over
// the same edges (the second starts from the first's F_d, mask logits and hidden state) and the state after them.
struct OperatorRun {
  std::vector<at::Tensor> encoded;
  slam::UpdateResult first, second;
  slam::EdgeState state;
};

OperatorRun RunOperator(const net::D3FlowNet& model, const std::string& amp, int64_t chunk) {
  torch::NoGradGuard ng;
  const int64_t H = 48, W = 64, h = H / 8, w = W / 8, frames = 5;
  const torch::Device dev(kDevice);
  auto op = std::make_shared<slam::NetUpdateOperator>(model, false, kDevice);
  op->SetAmp(amp);
  op->SetEdgeChunk(chunk);
  // The frame buffer as Slam::Setup makes it (features stored in half on CUDA).
  slam::FrameBuffer buf(8, h, w, torch::TensorOptions().device(dev), dev.is_cuda() ? at::kHalf : at::kFloat);
  OperatorRun r;
  for (int64_t i = 0; i < frames; ++i) {
    slam::FrameInput f;
    f.index = i;
    f.timestamp = 0.1 * double(i);
    torch::manual_seed(300 + uint64_t(i));
    f.image = (torch::rand({3, H, W}) * 255).to(at::kByte);
    f.fx = f.fy = 40;
    f.cx = W / 2.0;
    f.cy = H / 2.0;
    slam::EncodedFrame e = op->Encode(f);
    for (const auto& t : e.tensors) r.encoded.push_back(t.cpu());
    op->Store(e, buf, buf.Append(i, f.timestamp));
  }
  std::vector<int64_t> vi{0, 1, 2, 1, 3, 4, 0, 2, 3}, vj{1, 0, 3, 2, 4, 3, 2, 1, 1};
  auto ii = torch::tensor(vi, torch::kLong), jj = torch::tensor(vj, torch::kLong);
  const int64_t e = ii.size(0);
  torch::manual_seed(6);
  auto coords1 = (geo::CoordsGrid(h, w, torch::TensorOptions()).unsqueeze(0) + torch::randn({e, h, w, 2})).to(dev);
  auto prev = coords1 + 0.5 * torch::randn({e, h, w, 2}).to(dev);
  r.state = op->InitEdges(buf, ii, jj, slam::EdgeCorr::kAlt);
  r.first = op->Update(buf, ii, jj, coords1, prev, r.state);
  r.second = op->Update(buf, ii, jj, coords1 + 0.1, r.first.target, r.state);
  return r;
}

net::D3FlowNet RandomNet() {
  torch::manual_seed(5);
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  no.zero_init_dynamic_heads = false;  // a non-zero F_d and mask increment
  return net::D3FlowNet(no);
}

// max |a - b| / max(1, max |b|), on the CPU; both must be float32 and of the same shape.
double RelErr(const at::Tensor& a, const at::Tensor& b, const std::string& what) {
  EXPECT_EQ(a.scalar_type(), at::kFloat) << what;
  EXPECT_EQ(b.scalar_type(), at::kFloat) << what;
  EXPECT_EQ(a.sizes(), b.sizes()) << what;
  if (a.sizes() != b.sizes()) return 1e9;
  const auto ac = a.cpu().to(at::kFloat), bc = b.cpu().to(at::kFloat);
  EXPECT_TRUE(torch::isfinite(ac).all().item<bool>()) << what;
  return (ac - bc).abs().max().item<double>() / std::max(1.0, bc.abs().max().item<double>());
}

// Bounds, as max |x - x_fp32| / max(1, max |x_fp32|) over a tensor. Measured with bf16 on the CPU (2 cores,
// LibTorch 1.13.1; the test prints every value): the encoded features up to 0.053 (net0 = tanh of the context
// encoder, whose 256 output channels are not normalised), the GRU hidden state 0.039, F_d and the mask logits
// 0.005; what the factor graph gets -- targets, weights w_d, damping eta, masks -- 1.0e-3 at most. bf16 keeps 8
// bits of mantissa (a relative step of 2^-8 = 0.4 %) and a 3x3 conv over 128-640 input channels sums that rounding;
// the bounds leave about 2x (features, state) and 10x (outputs). fp16 (10 bits) is 4x finer: the same bounds on CUDA,
// where they are not measured yet.
constexpr double kFeatureBound = 0.1;  // encoded features, GRU hidden state, F_d, mask logits
constexpr double kOutputBound = 0.01;  // target, weight, eta, mask

TEST(NetUpdateOperatorAmp, OutputsAreFloat32AndCloseToFp32) {
  SKIP_WITHOUT_DEVICE();
  const net::D3FlowNet model = RandomNet();
  const OperatorRun ref = RunOperator(model, "off", 0);
  for (const std::string& amp : kAmps) {
    SCOPED_TRACE("amp " + amp + " on " + kDevice);
    const OperatorRun got = RunOperator(model, amp, 0);
    double worst = 0;
    std::string worst_what;
    auto check = [&](const at::Tensor& a, const at::Tensor& b, const std::string& what, double bound) {
      const double d = RelErr(a, b, what);
      std::printf("  %s %s: rel. deviation from fp32 %.3g (bound %.3g)\n", amp.c_str(), what.c_str(), d, bound);
      EXPECT_LT(d, bound) << what;
      if (d > worst) {
        worst = d;
        worst_what = what;
      }
    };
    ASSERT_EQ(got.encoded.size(), ref.encoded.size());
    const char* names[] = {"fmap", "net0", "inp"};
    for (size_t k = 0; k < ref.encoded.size(); ++k)
      check(got.encoded[k], ref.encoded[k], std::string("encoded ") + names[k % 3], kFeatureBound);
    for (const auto& [g, r, tag] : {std::make_tuple(&got.first, &ref.first, "1st"),
                                    std::make_tuple(&got.second, &ref.second, "2nd")}) {
      check(g->target, r->target, std::string(tag) + " target", kOutputBound);
      check(g->weight, r->weight, std::string(tag) + " weight", kOutputBound);
      check(g->eta, r->eta, std::string(tag) + " eta", kOutputBound);
      check(g->mask, r->mask, std::string(tag) + " mask", kOutputBound);
    }
    const char* state_names[] = {"hidden state", "dyn_flow", "mask_logits"};
    ASSERT_EQ(got.state.size(), ref.state.size());
    for (size_t k = 0; k < ref.state.size(); ++k) check(got.state[k], ref.state[k], state_names[k], kFeatureBound);
    std::printf("%s on %s: worst rel. deviation %.3g (%s)\n", amp.c_str(), kDevice.c_str(), worst,
                worst_what.c_str());
    // Autocast ran: the reduced precision shows in the outputs (an fp32 run would match to ~1e-6).
    EXPECT_GT(RelErr(got.second.target, ref.second.target, "target"), 1e-5);
    // Under autocast the edge chunks give the unchunked outputs too (GraphAgg's chunked sum takes a low-precision
    // conv output into the hidden state's fp32 sum).
    const OperatorRun chunked = RunOperator(model, amp, 3);
    EXPECT_LT(RelErr(chunked.second.target, got.second.target, "chunked target"), kOutputBound);
    EXPECT_LT(RelErr(chunked.second.eta, got.second.eta, "chunked eta"), kOutputBound);
    EXPECT_LT(RelErr(chunked.state[0], got.state[0], "chunked hidden state"), kFeatureBound);
  }
}

// Tiny synthetic sequence, the bundled trained weights with their recorded SLAM settings (as `d3flow eval` runs
// them), the TinyRun thresholds of the oracle tests otherwise.
SequenceRun RunTiny(const std::string& amp, slam::Mode mode, const data::SynthOptions& so) {
  data::Sequence seq = SynthSequence(so, "amp");
  SlamRunOptions o = testing::TinyRun(mode);
  o.oracle = false;
  o.weights = std::string(D3FLOW_SOURCE_DIR) + "/models/d3flow_h200_run16a.pt";
  o.slam.device = kDevice;
  o.slam.amp = amp;
  SequenceRun r = RunSequence(seq, o);
  std::printf("[%s amp %s] %s: frames %zu keyframes %lld  ATE %.4g m  path %.3f m  %.1f s\n", kDevice.c_str(),
              amp.c_str(), slam::ToString(mode).c_str(), r.estimate.size(), (long long)r.result.stats.keyframes,
              r.ate_rmse, r.path_length, r.seconds);
  return r;
}


// On the CPU mono only (about 20 s per run at 12 frames of 160x120); on CUDA mono and stereo.
TEST(SlamAmp, EndToEndAteCloseToFp32) {
  SKIP_WITHOUT_DEVICE();
  // 12 frames of 160x120 (a 20x15 grid), 6 keyframes: the trained network's motion filter, warm-up, frontend,
  // backend and filler all run.
  const data::SynthOptions so = testing::TinyScene(12, 0, 1);
#ifdef D3FLOW_TEST_CUDA
  const std::vector<slam::Mode> modes = {slam::Mode::kMono, slam::Mode::kStereo};
#else
  const std::vector<slam::Mode> modes = {slam::Mode::kMono};
#endif
  for (slam::Mode mode : modes) {
    const SequenceRun ref = RunTiny("off", mode, so);
    ASSERT_TRUE(ref.evaluated) << ref.note;
    for (const std::string& amp : kAmps) {
      SCOPED_TRACE(amp + " " + slam::ToString(mode));
      const SequenceRun got = RunTiny(amp, mode, so);
      ASSERT_TRUE(got.evaluated) << got.note;
      ASSERT_EQ(got.estimate.size(), ref.estimate.size());
      for (const auto& p : got.result.poses_cw)
        for (double v : p) ASSERT_TRUE(std::isfinite(v));
      const double moved = testing::MaxCentreDistance(got.result, ref.result);
      std::printf("[%s amp %s] %s: ATE %.5f m vs fp32 %.5f m (|diff| %.2g m), camera centres up to %.3g m from "
                  "fp32's (path %.3f m)\n",
                  kDevice.c_str(), amp.c_str(), slam::ToString(mode).c_str(), got.ate_rmse, ref.ate_rmse,
                  std::abs(got.ate_rmse - ref.ate_rmse), moved, ref.path_length);
      // Bounds (measured on the CPU with bf16, mono: ATE 0.04187 m against fp32's 0.04185 m over a 1.199 m path,
      // camera centres at most 3.5e-4 m from fp32's; the printed lines give this run's): the ATE within 5 % of
      // fp32's + 0.1 % of the path (0.0033 m here), the camera centres within 0.5 % of the path (0.006 m).
      EXPECT_LE(std::abs(got.ate_rmse - ref.ate_rmse), 0.05 * ref.ate_rmse + 0.001 * ref.path_length);
      EXPECT_LE(moved, 0.005 * ref.path_length);
    }
  }
}

#ifndef D3FLOW_TEST_CUDA
std::string InvalidMessage(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

TEST(SlamAmp, BadValuesAreRefusedNamingTheOption) {
  slam::SlamOptions o;
  o.amp = "fp8";
  std::string e = InvalidMessage([&] { o.Validate(); });
  EXPECT_NE(e.find("SlamOptions::amp = fp8"), std::string::npos) << e;
  EXPECT_NE(e.find("off | fp16 | bf16"), std::string::npos) << e;
  o.amp = "fp16";  // device cpu
  e = InvalidMessage([&] { o.Validate(); });
  EXPECT_NE(e.find("SlamOptions::amp = fp16"), std::string::npos) << e;
  EXPECT_NE(e.find("fp16 needs a CUDA device (device = cpu)"), std::string::npos) << e;
  o.amp = "bf16";
  EXPECT_EQ(InvalidMessage([&] { o.Validate(); }), "");
  o.amp = "off";
  EXPECT_EQ(InvalidMessage([&] { o.Validate(); }), "");
  o.device = "cuda";
  o.amp = "fp16";
  EXPECT_EQ(InvalidMessage([&] { o.Validate(); }), "");  // valid as options; the device is checked when it runs

  auto op = std::make_shared<slam::NetUpdateOperator>(RandomNet(), false, "cpu");
  e = InvalidMessage([&] { op->SetAmp("fp16"); });
  EXPECT_NE(e.find("SlamOptions::amp fp16 needs a CUDA device"), std::string::npos) << e;
  e = InvalidMessage([&] { op->SetAmp("half"); });
  EXPECT_NE(e.find("SlamOptions::amp 'half'"), std::string::npos) << e;
  EXPECT_EQ(op->amp_dtype(), c10::ScalarType::Undefined);
  op->SetAmp("bf16");
  EXPECT_EQ(op->amp_dtype(), c10::ScalarType::BFloat16);

  // d3flow eval's path: RunSequence refuses before anything runs.
  data::Sequence seq = SynthSequence(testing::TinyScene(4, 0, 1), "bad-amp");
  SlamRunOptions r = testing::TinyRun(slam::Mode::kMono);
  r.oracle = false;
  r.slam.amp = "fp16";
  e = InvalidMessage([&] { RunSequence(seq, r); });
  EXPECT_NE(e.find("SlamOptions::amp = fp16"), std::string::npos) << e;
}
#endif

}  // namespace
}  // namespace eval
}  // namespace d3flow
