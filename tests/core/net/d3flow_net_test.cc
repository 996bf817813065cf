// D3FlowNet: output shapes, gradients to every parameter, the parameter count (DROID + new heads), convex
// upsampling of constants, checkpoint round trip and DROID state-dict import.
#include <gtest/gtest.h>
#include <torch/csrc/jit/serialization/pickle.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/net/d3flow_net.h"
#include "core/net/upsample.h"
#include "core/net/weights.h"

namespace d3flow {
namespace net {
namespace {

struct Clip {
  torch::Tensor images, poses, disps, intrinsics, ii, jj;
};

Clip TinyClip(int64_t n, int64_t ht, int64_t wd) {
  Clip c;
  c.images = torch::rand({1, n, 3, ht, wd}) * 255;
  auto xi = torch::zeros({1, n, 6});
  for (int64_t k = 0; k < n; ++k) xi[0][k][0] = 0.1 * k;
  c.poses = geo::Exp(geo::Group::kSE3, xi);
  c.disps = torch::ones({1, n, ht / 8, wd / 8});
  c.intrinsics = torch::tensor({wd / 8.0, wd / 8.0, wd / 16.0, ht / 16.0}).view({1, 1, 4}).repeat({1, n, 1});
  std::vector<int64_t> ii, jj;
  for (int64_t a = 0; a < n; ++a)
    for (int64_t b = 0; b < n; ++b)
      if (a != b) {
        ii.push_back(a);
        jj.push_back(b);
      }
  c.ii = torch::tensor(ii, torch::kLong);
  c.jj = torch::tensor(jj, torch::kLong);
  return c;
}

TEST(D3FlowNet, ShapesAndGradientsReachEveryParameter) {
  torch::manual_seed(0);
  D3FlowNetOptions opt;
  opt.ba.fixedp = 1;
  opt.zero_init_dynamic_heads = false;  // zero last layers block the heads' gradients at step 0 (by design)
  D3FlowNet model(opt);
  Clip c = TinyClip(2, 32, 48);
  auto outs = model->forward(c.images, c.poses, c.disps, c.intrinsics, c.ii, c.jj, 2);
  ASSERT_EQ(outs.size(), 2u);
  const auto& o = outs.back();
  EXPECT_EQ(o.poses.sizes(), torch::IntArrayRef({1, 2, 7}));
  EXPECT_EQ(o.disps.sizes(), torch::IntArrayRef({1, 2, 4, 6}));
  EXPECT_EQ(o.optical_flow.sizes(), torch::IntArrayRef({1, 2, 4, 6, 2}));
  EXPECT_EQ(o.disps_up.sizes(), torch::IntArrayRef({1, 2, 32, 48}));
  EXPECT_EQ(o.optical_flow_up.sizes(), torch::IntArrayRef({1, 2, 32, 48, 2}));
  EXPECT_EQ(o.mask_logits_up.sizes(), torch::IntArrayRef({1, 2, 32, 48, 2}));
  EXPECT_TRUE(torch::allclose(o.optical_flow, o.static_flow + o.dynamic_flow));
  torch::Tensor loss = torch::zeros({});
  for (const auto& it : outs) {
    loss = loss + it.disps_up.mean() + it.optical_flow_up.abs().mean() + it.static_flow_up.abs().mean() +
           torch::sigmoid(it.mask_logits_up).mean() + it.weight.mean() +
           geo::Log(geo::Group::kSE3, it.poses).abs().sum();
  }
  loss.backward();
  int64_t without = 0;
  for (const auto& p : model->named_parameters()) {
    const bool ok = p.value().grad().defined() && p.value().grad().abs().sum().item<double>() > 0;
    if (!ok) {
      ++without;
      ADD_FAILURE() << "no gradient reaches " << p.key();
    }
  }
  std::cout << model->named_parameters().size() << " parameter tensors, " << without << " without gradient\n";
}

// SF ablation (dynamic_branch = false): F_d stays 0, M_d stays 1, so the DBA weight is sigmoid(confidence);
// the same parameters otherwise.
TEST(D3FlowNet, StaticFlowOnlySwitchesTheDynamicBranchOff) {
  torch::manual_seed(3);
  D3FlowNetOptions opt;
  opt.ba.fixedp = 1;
  opt.dynamic_branch = false;
  opt.zero_init_dynamic_heads = false;  // random heads, so the dual model below has a non-zero F_d
  D3FlowNet model(opt);
  Clip c = TinyClip(2, 32, 48);
  auto outs = model->forward(c.images, c.poses, c.disps, c.intrinsics, c.ii, c.jj, 2);
  for (const auto& o : outs) {
    EXPECT_EQ(o.dynamic_flow.abs().max().item<double>(), 0.0);
    EXPECT_TRUE(o.optical_flow.equal(o.static_flow + o.dynamic_flow));
    EXPECT_GT(torch::sigmoid(o.mask_logits).min().item<double>(), 1.0 - 1e-6);
    EXPECT_TRUE(torch::allclose(o.weight, torch::sigmoid(o.confidence), 1e-6, 1e-7));
  }
  // The dual-flow model on the same input and weights does use its dynamic branch.
  D3FlowNetOptions dual = opt;
  dual.dynamic_branch = true;
  D3FlowNet m2(dual);
  {
    torch::NoGradGuard ng;
    auto pa = model->named_parameters(), pb = m2->named_parameters();
    for (const auto& p : pa) pb[p.key()].copy_(p.value());
  }
  auto o2 = m2->forward(c.images, c.poses, c.disps, c.intrinsics, c.ii, c.jj, 2).back();
  EXPECT_GT(o2.dynamic_flow.abs().max().item<double>(), 0.0);
  // The flag travels with the network checkpoint.
  const std::string path = ::testing::TempDir() + "d3flow_sf_ckpt_test.pt";
  SaveCheckpoint(model, path);
  D3FlowNet loaded;
  EXPECT_TRUE(loaded->options().dynamic_branch);
  LoadCheckpoint(loaded, path);
  EXPECT_FALSE(loaded->options().dynamic_branch);
  SaveCheckpoint(m2, path);
  EXPECT_EQ(LoadCheckpoint(loaded, path).filter_thresh, 0.0);  // none recorded
  EXPECT_TRUE(loaded->options().dynamic_branch);
  // The calibrated motion-filter threshold travels with the weights too; bad values are refused on save.
  CheckpointMeta meta;
  meta.filter_thresh = 0.35;
  SaveCheckpoint(m2, path, meta);
  EXPECT_DOUBLE_EQ(LoadCheckpoint(loaded, path).filter_thresh, 0.35);
  meta.filter_thresh = -1;
  EXPECT_THROW(SaveCheckpoint(m2, path, meta), InvalidArgument);
  meta.filter_thresh = std::nan("");
  EXPECT_THROW(SaveCheckpoint(m2, path, meta), InvalidArgument);
  // So do the SLAM's keyframe threshold and motion model; -1 = none recorded.
  meta = CheckpointMeta();
  EXPECT_EQ(LoadCheckpoint(loaded, path).keyframe_thresh, -1.0);
  meta.keyframe_thresh = 1.0;
  meta.motion_damping = 0.5;
  SaveCheckpoint(m2, path, meta);
  const CheckpointMeta back = LoadCheckpoint(loaded, path);
  EXPECT_DOUBLE_EQ(back.keyframe_thresh, 1.0);
  EXPECT_DOUBLE_EQ(back.motion_damping, 0.5);
  EXPECT_DOUBLE_EQ(back.filter_thresh, 0.0);
  meta.motion_damping = 1.5;
  EXPECT_THROW(SaveCheckpoint(m2, path, meta), InvalidArgument);
  meta.motion_damping = -1;
  meta.keyframe_thresh = -0.5;
  EXPECT_THROW(SaveCheckpoint(m2, path, meta), InvalidArgument);
  std::remove(path.c_str());
}

TEST(D3FlowNet, ParameterCountIsDroidPlusNewHeads) {
  D3FlowNet model;
  const int64_t total = CountParameters(model), fnet = CountParameters(model, "fnet."),
                cnet = CountParameters(model, "cnet.");
  const int64_t dyn = CountParameters(model, "update.dyn_encoder.") + CountParameters(model, "update.dyn_flow.") +
                      CountParameters(model, "update.mask.");
  const int64_t update_droid = CountParameters(model, "update.") - dyn;
  std::cout << "fnet " << fnet << ", cnet " << cnet << ", update (DROID part) " << update_droid
            << " -> DROID total " << fnet + cnet + update_droid << "; new D3Flow parts " << dyn << " (dyn_encoder "
            << CountParameters(model, "update.dyn_encoder.") << ", dyn_flow " << CountParameters(model, "update.dyn_flow.")
            << ", mask " << CountParameters(model, "update.mask.") << "); total " << total << "\n";
  EXPECT_NEAR(static_cast<double>(fnet + cnet + update_droid), 4.0e6, 0.1e6);  // DROID-SLAM's ~4.0 M
  EXPECT_EQ(total, fnet + cnet + update_droid + dyn);
}

TEST(ConvexUpsample, ConstantFieldStaysConstant) {
  auto data = torch::full({1, 2, 3, 4, 2}, 1.5);
  auto mask = torch::randn({1, 2, 576, 3, 4});
  auto up = ConvexUpsample(data, mask, 8.0);
  EXPECT_EQ(up.sizes(), torch::IntArrayRef({1, 2, 24, 32, 2}));
  // Interior pixels average 9 equal neighbours; the border ones see zero padding.
  EXPECT_NEAR(up.slice(2, 8, 16).slice(3, 8, 24).min().item<double>(), 12.0, 1e-5);
  EXPECT_NEAR(up.slice(2, 8, 16).slice(3, 8, 24).max().item<double>(), 12.0, 1e-5);
}

TEST(Weights, CheckpointRoundTrip) {
  torch::manual_seed(1);
  D3FlowNet a, b;
  const std::string path = ::testing::TempDir() + "d3flow_ckpt_test.pt";
  SaveCheckpoint(a, path);
  LoadCheckpoint(b, path);
  auto pa = a->named_parameters(), pb = b->named_parameters();
  for (const auto& p : pa) EXPECT_TRUE(p.value().equal(pb[p.key()])) << p.key();
  EXPECT_THROW(LoadCheckpoint(b, path + ".missing"), std::exception);
  std::remove(path.c_str());
}

// --fp16 storage: every floating tensor comes back as the float16 rounding of the original (to float32, within
// float16's 2^-11 relative step), the file is about half the size, and the load says it was float16.
TEST(Weights, Fp16CheckpointHalvesTheFileAndRoundsEachTensor) {
  torch::manual_seed(3);
  D3FlowNet a, b, c;
  const std::string p32 = ::testing::TempDir() + "d3flow_ckpt_fp32.pt", p16 = ::testing::TempDir() + "d3flow_ckpt_fp16.pt";
  CheckpointMeta m;
  m.filter_thresh = 0.3;
  SaveCheckpoint(a, p32, m);
  m.fp16 = true;
  SaveCheckpoint(a, p16, m);
  const auto s32 = std::filesystem::file_size(p32), s16 = std::filesystem::file_size(p16);
  EXPECT_LT(double(s16), 0.55 * double(s32)) << s16 << " vs " << s32;
  EXPECT_FALSE(LoadCheckpoint(c, p32).fp16);
  const CheckpointMeta back = LoadCheckpoint(b, p16);
  EXPECT_TRUE(back.fp16);
  EXPECT_DOUBLE_EQ(back.filter_thresh, 0.3);
  auto pa = a->named_parameters(), pb = b->named_parameters();
  int64_t changed = 0;
  for (const auto& p : pa) {
    const auto& x = p.value();
    const auto& y = pb[p.key()];
    ASSERT_EQ(y.scalar_type(), torch::kFloat) << p.key();
    EXPECT_TRUE(y.equal(x.to(torch::kHalf).to(torch::kFloat))) << p.key();
    // |y - x| <= 2^-11 |x| (round to nearest) or below float16's smallest normal step for tiny values
    EXPECT_LE(((y - x).abs() - x.abs() * std::ldexp(1.0, -11) - 6e-8).max().item<double>(), 0.0) << p.key();
    changed += (y != x).sum().item<int64_t>();
  }
  EXPECT_GT(changed, 0);  // the rounding really happened (the test can fail)
  std::remove(p32.c_str());
  std::remove(p16.c_str());
}

// A model soup: every parameter of the average is the weighted mean of the files' (checked element by element
// against the three models in memory), the first file's meta comes back, and bad input is refused by name.
TEST(Weights, AverageCheckpointsIsTheWeightedMeanOfTheFiles) {
  torch::manual_seed(5);
  D3FlowNet a, b, c, avg;
  const std::string d = ::testing::TempDir();
  const std::string pa = d + "soup_a.pt", pb = d + "soup_b.pt", pc = d + "soup_c.pt";
  CheckpointMeta ma;
  ma.filter_thresh = 0.3;
  ma.keyframe_thresh = 2.5;
  SaveCheckpoint(a, pa, ma);
  SaveCheckpoint(b, pb);
  SaveCheckpoint(c, pc);
  const CheckpointMeta back = AverageCheckpoints(avg, {pa, pb, pc}, {2.0, 1.0, 1.0});
  EXPECT_DOUBLE_EQ(back.filter_thresh, 0.3);
  EXPECT_DOUBLE_EQ(back.keyframe_thresh, 2.5);
  auto qa = a->named_parameters(), qb = b->named_parameters(), qc = c->named_parameters();
  int64_t differs = 0;
  for (const auto& p : avg->named_parameters()) {
    const at::Tensor want = 0.5 * qa[p.key()] + 0.25 * qb[p.key()] + 0.25 * qc[p.key()];
    EXPECT_LE((p.value() - want).abs().max().item<double>(), 1e-6 * (1 + want.abs().max().item<double>())) << p.key();
    differs += (p.value() != qa[p.key()]).sum().item<int64_t>();
  }
  EXPECT_GT(differs, 0);  // the inputs were different weights: the mean is not one of them
  // One file with weight 1 gives that file back.
  D3FlowNet one;
  AverageCheckpoints(one, {pb}, {1.0});
  for (const auto& p : one->named_parameters()) EXPECT_TRUE(p.value().equal(qb[p.key()])) << p.key();
  // Refused: sizes, weights, mixing SF-ablation weights with dual-flow ones.
  EXPECT_THROW(AverageCheckpoints(avg, {}, {}), InvalidArgument);
  EXPECT_THROW(AverageCheckpoints(avg, {pa, pb}, {1.0}), InvalidArgument);
  EXPECT_THROW(AverageCheckpoints(avg, {pa, pb}, {1.0, -1.0}), InvalidArgument);
  EXPECT_THROW(AverageCheckpoints(avg, {pa, pb}, {0.0, 0.0}), InvalidArgument);
  D3FlowNetOptions sf;
  sf.dynamic_branch = false;
  D3FlowNet s(sf);
  const std::string ps = d + "soup_sf.pt";
  SaveCheckpoint(s, ps);
  try {
    AverageCheckpoints(avg, {pa, ps}, {1.0, 1.0});
    ADD_FAILURE() << "SF and dual-flow weights were averaged";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find(ps), std::string::npos) << e.what();
  }
  for (const auto& p : {pa, pb, pc, ps}) std::remove(p.c_str());
}

TEST(Weights, LoadsDroidStateDictIntoSharedNames) {
  torch::manual_seed(2);
  D3FlowNet ref;
  // A state dict in DROID's naming (DataParallel "module." prefix, 3-channel weight/delta heads as in droid.pth,
  // an entry we do not have), written with torch.save's format.
  c10::impl::GenericDict dict(c10::StringType::get(), c10::TensorType::get());
  std::map<std::string, torch::Tensor> expect;
  for (const auto& p : ref->named_parameters()) {
    const std::string& k = p.key();
    if (k.rfind("update.dyn_encoder.", 0) == 0 || k.rfind("update.dyn_flow.", 0) == 0 || k.rfind("update.mask.", 0) == 0)
      continue;
    auto t = torch::randn(p.value().sizes());
    expect[k] = t;
    if (k.rfind("update.weight.2.", 0) == 0 || k.rfind("update.delta.2.", 0) == 0) {
      auto extra = torch::randn(p.value().sizes()).slice(0, 0, 1);
      t = torch::cat({t, extra}, 0);
    }
    dict.insert("module." + k, t);
  }
  dict.insert("module.droid_only.weight", torch::zeros({3}));
  const std::string path = ::testing::TempDir() + "droid_state_dict_test.pth";
  {
    auto bytes = torch::pickle_save(c10::IValue(dict));
    std::ofstream(path, std::ios::binary).write(bytes.data(), bytes.size());
  }
  D3FlowNet model;
  auto report = LoadDroidStateDict(model, path);
  auto params = model->named_parameters();
  for (const auto& kv : expect) EXPECT_TRUE(params[kv.first].equal(kv.second)) << kv.first;
  EXPECT_EQ(report.loaded.size(), expect.size());
  ASSERT_EQ(report.unused.size(), 1u);
  EXPECT_EQ(report.unused[0], "module.droid_only.weight");
  for (const auto& name : report.not_in_file) {
    EXPECT_TRUE(name.rfind("update.dyn_", 0) == 0 || name.rfind("update.mask.", 0) == 0) << name;
  }
  EXPECT_EQ(report.not_in_file.size(), 12u);  // 3 new modules x 2 convs x (weight, bias)
  EXPECT_EQ(params["update.dyn_encoder.2.weight"].abs().sum().item<double>(), 0.0);  // starts as DROID
  std::remove(path.c_str());
}

}  // namespace
}  // namespace net
}  // namespace d3flow

namespace d3flow {
namespace net {
namespace {
// The default random initialisation starts the dynamic branch at rest: F_d = 0 and the mask logits at their
// initial value, every iteration, until training moves the heads' last layers.
TEST(D3FlowNet, ZeroInitialisedDynamicHeadsStartAtRest) {
  torch::manual_seed(5);
  D3FlowNetOptions opt;
  opt.ba.fixedp = 1;
  D3FlowNet model(opt);
  Clip c = TinyClip(2, 32, 48);
  torch::NoGradGuard ng;
  auto outs = model->forward(c.images, c.poses, c.disps, c.intrinsics, c.ii, c.jj, 2);
  for (const auto& o : outs) {
    EXPECT_EQ(o.dynamic_flow.abs().max().item<double>(), 0.0);
    EXPECT_EQ((o.mask_logits - opt.initial_mask_logit).abs().max().item<double>(), 0.0);
  }
  D3FlowNetOptions random = opt;
  random.zero_init_dynamic_heads = false;
  D3FlowNet m2(random);
  auto o2 = m2->forward(c.images, c.poses, c.disps, c.intrinsics, c.ii, c.jj, 1);
  EXPECT_GT(o2.back().dynamic_flow.abs().max().item<double>(), 0.0);
}
// UpdateModule::SetEdgeChunk: the per-edge part over chunks of edges gives the outputs of one pass over all edges
// (including the graph aggregation over edges that share a source frame across chunk borders); < 0 is refused.
TEST(UpdateModule, EdgeChunksGiveTheSameOutputs) {
  torch::manual_seed(11);
  UpdateModule up;
  up->eval();
  const int64_t e = 7, h = 6, w = 8;
  auto net = torch::randn({1, e, 128, h, w}), inp = torch::randn({1, e, 128, h, w});
  auto corr = torch::randn({1, e, 196, h, w}), motion = torch::randn({1, e, 4, h, w});
  auto dyn = torch::rand({1, e, 4, h, w});
  auto ii = torch::tensor({0, 0, 1, 2, 2, 2, 3}, torch::kLong);
  torch::NoGradGuard ng;
  const auto ref = up->forward(net, inp, corr, motion, dyn, ii);
  for (int64_t k : {1, 3, 6, 7, 100}) {
    up->SetEdgeChunk(k);
    EXPECT_EQ(up->edge_chunk(), k);
    const auto got = up->forward(net, inp, corr, motion, dyn, ii);
    auto same = [&](const at::Tensor& a, const at::Tensor& b, const char* what) {
      ASSERT_EQ(a.sizes(), b.sizes()) << what << " chunk " << k;
      EXPECT_LT((a - b).abs().max().item<double>(), 1e-5) << what << " chunk " << k;
    };
    same(got.net, ref.net, "net");
    same(got.delta, ref.delta, "delta");
    same(got.weight, ref.weight, "weight");
    same(got.dyn_flow, ref.dyn_flow, "dyn_flow");
    same(got.mask_delta, ref.mask_delta, "mask_delta");
    same(got.agg.eta, ref.agg.eta, "agg.eta");
    same(got.agg.upmask, ref.agg.upmask, "agg.upmask");
  }
  EXPECT_GT(ref.delta.abs().max().item<double>(), 0.0);  // random weights: the outputs are not all zero
  EXPECT_THROW(up->SetEdgeChunk(-1), InvalidArgument);
}

// GraphAgg's conv1 + scatter over chunks of edges (accumulated into the per-frame sum) gives the outputs and the
// gradients of one pass over all edges, up to float summation order; unsorted sources cross the chunk borders.
TEST(GraphAgg, EdgeChunksGiveTheSameOutputs) {
  torch::manual_seed(13);
  GraphAgg agg;
  const int64_t e = 8, h = 5, w = 7;
  auto net = torch::randn({1, e, 128, h, w});
  auto ii = torch::tensor({3, 0, 0, 2, 1, 2, 2, 3}, torch::kLong);
  auto grads = [&](int64_t chunk, GraphAggOutput* out) {
    auto x = net.clone().requires_grad_(true);
    *out = agg->forward(x, ii, chunk);
    (out->eta.sum() + 1e-3 * out->upmask.sum()).backward();
    return x.grad();
  };
  GraphAggOutput ref;
  const auto ref_grad = grads(0, &ref);
  EXPECT_EQ(ref.frames.sizes(), at::IntArrayRef({4}));
  for (int64_t k : {int64_t(1), int64_t(3), int64_t(7), e, int64_t(100)}) {
    GraphAggOutput got;
    const auto got_grad = grads(k, &got);
    auto same = [&](const at::Tensor& a, const at::Tensor& b, const char* what) {
      ASSERT_EQ(a.sizes(), b.sizes()) << what << " chunk " << k;
      const double scale = std::max(1e-3, b.abs().max().item<double>());
      EXPECT_LT((a - b).abs().max().item<double>(), 1e-5 * scale) << what << " chunk " << k;
    };
    same(got.eta, ref.eta, "eta");
    same(got.upmask, ref.upmask, "upmask");
    same(got_grad, ref_grad, "d/dnet");
    EXPECT_TRUE(got.frames.equal(ref.frames));
    EXPECT_TRUE(got.inverse.equal(ref.inverse));
  }
  EXPECT_GT(ref_grad.abs().max().item<double>(), 0.0);
}

// The chunk by size (SetEdgePixels, SlamOptions::operator_edge_pixels): edges = budget / (h w), at least 1, the
// smaller of the two settings when both are set, all edges when neither is.
TEST(UpdateModule, EdgePixelBudgetSetsTheChunkBySize) {
  UpdateModule up;
  EXPECT_EQ(up->ChunkFor(48, 30, 40), 48);           // nothing set
  up->SetEdgePixels(76800);                           // 64 edges at 240x320
  EXPECT_EQ(up->ChunkFor(48, 30, 40), 48);            // 240x320: the frontend's 48 edges stay whole
  EXPECT_EQ(up->ChunkFor(48, 30, 101), 25);           // 240x808: 76800 / 3030 = 25
  EXPECT_EQ(up->ChunkFor(48, 300, 400), 1);           // a budget below one edge still runs one at a time
  up->SetEdgeChunk(10);
  EXPECT_EQ(up->ChunkFor(48, 30, 40), 10);            // both set: the smaller
  EXPECT_EQ(up->ChunkFor(48, 30, 101), 10);
  up->SetEdgeChunk(0);
  up->SetEdgePixels(0);
  EXPECT_EQ(up->ChunkFor(48, 30, 101), 48);
  EXPECT_THROW(up->SetEdgePixels(-1), InvalidArgument);
  // The outputs with a budget equal those without (the chunks are EdgeChunksGiveTheSameOutputs' case).
  torch::manual_seed(12);
  up->eval();
  const int64_t e = 5, h = 4, w = 6;
  auto net = torch::randn({1, e, 128, h, w}), inp = torch::randn({1, e, 128, h, w});
  auto corr = torch::randn({1, e, 196, h, w}), motion = torch::randn({1, e, 4, h, w});
  auto dyn = torch::rand({1, e, 4, h, w});
  auto ii = torch::tensor({0, 1, 1, 2, 3}, torch::kLong);
  torch::NoGradGuard ng;
  const auto ref = up->forward(net, inp, corr, motion, dyn, ii);
  up->SetEdgePixels(2 * h * w);  // two edges at a time
  const auto got = up->forward(net, inp, corr, motion, dyn, ii);
  EXPECT_LT((got.delta - ref.delta).abs().max().item<double>(), 1e-5);
  EXPECT_LT((got.net - ref.net).abs().max().item<double>(), 1e-5);
}
}  // namespace
}  // namespace net
}  // namespace d3flow
