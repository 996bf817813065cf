// NetUpdateOperator: D3FlowNet's update module as the SLAM's update operator.
#include "core/slam/net_operator.h"

#include <algorithm>
#include <map>
#include <optional>

#include <torch/torch.h>

#include "common/error.h"
#include "core/ba/dba.h"
#include "core/geometry/projective.h"
#include "core/ops/amp.h"
#include "core/ops/corr_pyramid.h"
#include "core/ops/device_memory.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/profile.h"

namespace d3flow {
namespace slam {

NetUpdateOperator::NetUpdateOperator(net::D3FlowNet net, bool stereo, const std::string& device, double eta_mask)
    : net_(std::move(net)), stereo_(stereo), device_(device) {
  eta_mask_ = eta_mask >= 0 ? eta_mask : net_->options().eta_mask;
  net_->to(torch::Device(device_));
  net_->eval();
}

namespace {
// A network output in float32 (a no-op without autocast).
at::Tensor F32(const at::Tensor& t) { return t.defined() ? t.to(at::kFloat) : t; }
}  // namespace

void NetUpdateOperator::SetAmp(const std::string& amp) {
  amp_ = ops::ResolveInferenceAmp(amp, torch::Device(device_).type(), "SlamOptions::amp");
}

void NetUpdateOperator::SetNetDtype(const std::string& dtype, bool channels_last) {
  const bool cuda = torch::Device(device_).is_cuda();
  c10::ScalarType t = at::kFloat;
  if (dtype == "float16") t = at::kHalf;
  else if (dtype == "bfloat16") t = at::kBFloat16;
  else if (dtype != "float32")
    throw InvalidArgument(OptionError("SlamOptions", "net_dtype", dtype, "float32 | float16 | bfloat16"));
  if (t == at::kHalf && !cuda)
    throw InvalidArgument(OptionError("SlamOptions", "net_dtype", dtype,
                                      "float16 convolutions need a CUDA device (device = " + device_ + ")"));
  if (t != at::kFloat && amp_ != c10::ScalarType::Undefined)
    throw InvalidArgument(OptionError("SlamOptions", "net_dtype", dtype, "a network dtype other than float32 "
                                                                         "excludes autocast (SlamOptions::amp)"));
  if (channels_last && !cuda)
    throw InvalidArgument(OptionError("SlamOptions", "channels_last", "true",
                                      "the channels-last layout is for cuDNN (device = " + device_ + ")"));
  net_->to(t);
  if (channels_last) net::ParametersToChannelsLast(*net_);
  net_dtype_ = t;
  // Graphs hold the parameters by address, and the conversion replaced their storage: captured again on next use.
  if (graphs_) graphs_->Clear();
  if (encoder_graphs_) encoder_graphs_->Clear();
  if (motion_graphs_) motion_graphs_->Clear();
}

void NetUpdateOperator::SetCudaGraphs(bool on, net::UpdateGraphOptions options) {
  if (on && !torch::Device(device_).is_cuda())
    throw InvalidArgument(OptionError("SlamOptions", "cuda_graphs", "true",
                                      "CUDA graphs need a CUDA device (device = " + device_ +
                                          "): use --cuda-graphs off on the CPU"));
  graphs_ = on ? std::make_unique<net::UpdateGraphCache>(net_->update(), options) : nullptr;
}

void NetUpdateOperator::SetEncoderGraphs(bool on) {
  if (on && !torch::Device(device_).is_cuda())
    throw InvalidArgument(OptionError("SlamOptions", "encoder_graphs", "on",
                                      "CUDA graphs need a CUDA device (device = " + device_ +
                                          "): use --encoder-graphs off on the CPU"));
  encoder_graphs_ = on ? std::make_unique<net::CallGraphCache>("encoder") : nullptr;
  motion_graphs_ = on ? std::make_unique<net::CallGraphCache>("motion filter") : nullptr;
}

std::vector<at::Tensor> NetUpdateOperator::EncodeImages(const std::vector<at::Tensor>& images) {
  // The eager Encode's operations in its order (cast, stack, ExtractFeatures' normalisation), with the mean and std
  // made beforehand (ExtractFeatures uploads them from the host at each call, which a graph must not replay).
  std::vector<at::Tensor> imgs;
  for (const auto& t : images) imgs.push_back(t.to(net_dtype_));
  auto x = (at::stack(imgs, 0).unsqueeze(0) / 255.0 - image_mean_) / image_std_;  // [1, 1|2, 3, H, W]
  net::Features feats = net_->ExtractNormalized(x);
  std::vector<at::Tensor> out{F32(feats.fmaps[0][0]), F32(feats.net[0][0]), F32(feats.inp[0][0])};
  if (stereo_) out.push_back(F32(feats.fmaps[0][1]));
  return out;
}

EncodedFrame NetUpdateOperator::Encode(const FrameInput& f) {
  torch::NoGradGuard ng;
  const torch::Device dev(device_);
  EncodedFrame e;
  e.index = f.index;
  // SlamOptions::encoder_graphs (not under amp: autocast's weight-cast cache would be captured): the images go
  // through pinned memory to the device (outside the graph), are copied into the graph's static inputs, and the
  // features come back as clones of its static outputs.
  if (encoder_graphs_ && amp_ == c10::ScalarType::Undefined) {
    std::vector<at::Tensor> imgs{ops::HostToDevice(f.image, dev)};
    if (stereo_) imgs.push_back(ops::HostToDevice(f.image_right, dev));
    if (!image_mean_.defined() || image_mean_.device() != imgs[0].device() ||
        image_mean_.scalar_type() != net_dtype_) {
      // The graphs read the old constants by address: dropped with them.
      encoder_graphs_->Clear();
      const auto o = torch::TensorOptions().dtype(net_dtype_);
      image_mean_ = ops::HostToDevice(torch::tensor({0.485, 0.456, 0.406}, o), imgs[0].device()).view({1, 1, 3, 1, 1});
      image_std_ = ops::HostToDevice(torch::tensor({0.229, 0.224, 0.225}, o), imgs[0].device()).view({1, 1, 3, 1, 1});
    }
    // The tag: the network's dtype (the graph casts the images to it; SetNetDtype may change it).
    e.tensors = encoder_graphs_->Run(imgs, [this](const std::vector<at::Tensor>& in) { return EncodeImages(in); },
                                     int64_t(net_dtype_));
    return e;
  }
  // Host images through pinned memory (no host synchronisation on a GPU), cast on the device.
  std::vector<at::Tensor> imgs{ops::HostToDevice(f.image, dev).to(net_dtype_)};
  if (stereo_) imgs.push_back(ops::HostToDevice(f.image_right, dev).to(net_dtype_));
  net::Features feats;
  {
    ops::AutocastGuard autocast(dev.type(), amp_);
    feats = net_->ExtractFeatures(at::stack(imgs, 0).unsqueeze(0));  // [1, 1|2, C, h, w]
  }
  e.tensors = {F32(feats.fmaps[0][0]), F32(feats.net[0][0]), F32(feats.inp[0][0])};
  if (stereo_) e.tensors.push_back(F32(feats.fmaps[0][1]));
  return e;
}

void NetUpdateOperator::Store(const EncodedFrame& e, FrameBuffer& buffer, int64_t slot) {
  const auto shape = e.tensors[0].sizes();
  buffer.Feature("fmap", shape)[slot].copy_(e.tensors[0]);
  // ForFiller's frames carry the feature map only.
  if (e.tensors.size() > 1 && e.tensors[1].defined()) buffer.Feature("net", e.tensors[1].sizes())[slot].copy_(e.tensors[1]);
  if (e.tensors.size() > 2 && e.tensors[2].defined()) buffer.Feature("inp", e.tensors[2].sizes())[slot].copy_(e.tensors[2]);
  if (stereo_ && e.tensors.size() > 3 && e.tensors[3].defined())
    buffer.Feature("fmap_right", shape)[slot].copy_(e.tensors[3]);
}

EncodedFrame NetUpdateOperator::ForFiller(const EncodedFrame& e) const {
  EncodedFrame f;
  f.index = e.index;
  f.tensors = {e.tensors[0]};
  return f;
}

at::Tensor NetUpdateOperator::MotionFlowMean(const at::Tensor& fmap_ref, const at::Tensor& net_ref,
                                             const at::Tensor& inp_ref, const at::Tensor& fmap_new,
                                             const at::Tensor& grid) {
  const auto& opt = net_->options();
  const int64_t h = fmap_ref.size(-2), w = fmap_ref.size(-1);
  auto f1 = fmap_ref.to(at::kFloat).view({1, 1, -1, h, w});
  auto f2 = fmap_new.to(at::kFloat).view({1, 1, -1, h, w});
  ops::CorrPyramid vol(f1, f2, opt.corr_levels, opt.corr_radius);
  auto coords0 = grid.view({1, 1, h, w, 2});
  auto corr = vol.Lookup(coords0);
  auto net = net_ref.to(at::kFloat).view({1, 1, -1, h, w});
  auto inp = inp_ref.to(at::kFloat).view({1, 1, -1, h, w});
  auto motion = at::zeros({1, 1, 4, h, w}, f1.options());
  auto dyn = at::cat({at::zeros({1, 1, 2, h, w}, f1.options()), at::full({1, 1, 2, h, w}, 0.5, f1.options())}, 2);
  // The network under autocast (SlamOptions::amp); the lookups and the flow stay fp32. The per-edge pass only:
  // the graph aggregation (eta) of UpdateModule::forward is unused here (and its unique() of the edge's frames
  // synchronised the host with a GPU).
  auto forward = [&](const at::Tensor& hidden) {
    ops::AutocastGuard autocast(f1.device().type(), amp_);
    auto n = [&](const at::Tensor& t) { return t.to(net_dtype_); };  // SetNetDtype (a no-op in float32)
    return net_->update()->ForwardEdges(n(hidden), n(inp), n(corr), n(motion), n(dyn));
  };
  net::UpdateOutput up = forward(net);
  if (motion_iters_ <= 1) return F32(up.delta).norm(2, -1).mean();
  // k updates on the one edge without a BA: coords1 moves by each delta (motion features: the flow so far, and the
  // target minus coords1 = 0 since coords1 is the target), the hidden state carries over, as the SLAM's updates.
  auto flow = F32(up.delta);  // [1, 1, h, w, 2]
  for (int64_t it = 1; it < motion_iters_; ++it) {
    auto coords1 = coords0 + flow;
    corr = vol.Lookup(coords1);
    auto f = flow.permute({0, 1, 4, 2, 3});  // [1, 1, 2, h, w]
    motion = at::cat({f, at::zeros_like(f)}, 2).clamp(-64.0, 64.0);
    dyn = at::cat({f.clamp(-64.0, 64.0), at::full_like(f, 0.5)}, 2);
    up = forward(F32(up.net));
    flow = flow + F32(up.delta);
  }
  return flow.norm(2, -1).mean();
}

double NetUpdateOperator::MotionMagnitude(const FrameBuffer& buffer, int64_t ref_slot, const EncodedFrame& e) {
  torch::NoGradGuard ng;
  const auto& fmap = buffer.Feature("fmap");
  const auto fopt = fmap.options().dtype(at::kFloat);
  if (!grid_.defined() || grid_.size(0) != buffer.ht() || grid_.size(1) != buffer.wd() ||
      grid_.device() != fmap.device())
    grid_ = geo::CoordsGrid(buffer.ht(), buffer.wd(), fopt);  // never written in place
  const auto f1 = fmap[ref_slot].view({-1, buffer.ht(), buffer.wd()});
  const auto net = buffer.Feature("net")[ref_slot].view({-1, buffer.ht(), buffer.wd()});
  const auto inp = buffer.Feature("inp")[ref_slot].view({-1, buffer.ht(), buffer.wd()});
  const auto& f2 = e.tensors[0];
  // SlamOptions::encoder_graphs (not under amp): the whole estimate replayed from static copies of the four
  // feature maps and the grid (an input too, so that no graph holds a grid the operator has since remade); the one
  // host read of the mean stays outside it.
  if (motion_graphs_ && amp_ == c10::ScalarType::Undefined) {
    auto fn = [this](const std::vector<at::Tensor>& in) {
      return std::vector<at::Tensor>{MotionFlowMean(in[0], in[1], in[2], in[3], in[4])};
    };
    // The tag: what the graph bakes in besides its inputs (the network's dtype, the update iterations).
    const int64_t tag = int64_t(net_dtype_) * 1000 + motion_iters_;
    return motion_graphs_->Run({f1, net, inp, f2, grid_}, fn, tag)[0].item<double>();
  }
  return MotionFlowMean(f1, net, inp, f2, grid_).item<double>();
}

void NetUpdateOperator::SetMotionIterations(int64_t iters) {
  D3FLOW_CHECK_OPTION(iters >= 1, "SlamOptions", "filter_iters", std::to_string(iters));
  motion_iters_ = iters;
}

EdgeState NetUpdateOperator::InitEdges(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                                       EdgeCorr corr) {
  torch::NoGradGuard ng;
  const auto dev = buffer.options().device();
  auto idx = ops::HostToDevice(ii, dev);
  const int64_t e = ii.size(0), h = buffer.ht(), w = buffer.wd();
  auto net = buffer.Feature("net").index_select(0, idx).to(at::kFloat);
  auto o = buffer.options();
  // SF weights (no dynamic branch): a fully static mask that the updates leave alone (D3FlowNet::Update's rule).
  const double logit = net_->options().dynamic_branch ? net_->options().initial_mask_logit : 20.0;
  EdgeState st{net, at::zeros({e, h, w, 2}, o), at::full({e, h, w, 2}, logit, o)};
  const auto& opt = net_->options();
  // kHybrid: levels 1..L-1 (level 0 stays on the fly); a 1-level network has nothing to store.
  const int64_t first_level = corr == EdgeCorr::kHybrid ? 1 : 0;
  if (corr == EdgeCorr::kAlt || first_level >= opt.corr_levels) return st;
  // The edges' volume pyramids: sources' left fmaps against the targets' (stereo edges (i, i): frame i's right
  // fmap), float32 as ops::CorrIndex needs (the buffer keeps features as float16 on CUDA; the on-the-fly path
  // converts the same values).
  D3FLOW_PROFILE("corr_volume");
  auto iia = ii.accessor<int64_t, 1>();
  auto jja = jj.accessor<int64_t, 1>();
  std::vector<int64_t> rows, srcs;
  for (int64_t k = 0; k < e; ++k)
    if (iia[k] == jja[k]) {
      rows.push_back(k);
      srcs.push_back(iia[k]);
    }
  const auto& fmap = buffer.Feature("fmap");
  auto f1 = fmap.index_select(0, idx);
  auto f2 = fmap.index_select(0, ops::HostToDevice(jj, dev));
  if (!rows.empty()) {
    auto to_dev = [&](const std::vector<int64_t>& v) {
      return ops::HostToDevice(torch::tensor(v, torch::kLong), dev);
    };
    f2.index_copy_(0, to_dev(rows), buffer.Feature("fmap_right").index_select(0, to_dev(srcs)));
  }
  ops::CorrPyramid vol(f1.to(at::kFloat).unsqueeze(0), f2.to(at::kFloat).unsqueeze(0), opt.corr_levels,
                       opt.corr_radius, first_level);
  for (const auto& lv : vol.levels()) st.push_back(lv);  // [E, h, w, h >> l, w >> l] (B = 1), l >= first_level
  return st;
}

UpdateResult NetUpdateOperator::Update(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                                       const at::Tensor& coords1, const at::Tensor& prev_target, EdgeState& state) {
  torch::NoGradGuard ng;
  const auto& opt = net_->options();
  const auto o = buffer.options();
  const auto dev = o.device();
  const int64_t e = ii.size(0), h = buffer.ht(), w = buffer.wd();
  // State entries beyond the first three: the edges' stored volume levels (InitEdges' corr): all of them
  // (kVolume), or levels 1.. (kHybrid: level 0 on the fly); the first `on_the_fly` levels come from the
  // ops::AltCorrPyramid built below (all of them without stored levels).
  const int64_t stored = int64_t(state.size()) - 3;
  TORCH_CHECK(stored == 0 || stored == opt.corr_levels || stored == opt.corr_levels - 1,
              "NetUpdateOperator::Update: a state of ", state.size(), " tensors (3, 3 + ", opt.corr_levels,
              " or 3 + ", opt.corr_levels - 1, " volume levels)");
  const int64_t on_the_fly = opt.corr_levels - stored;
  auto idx = [&](const std::vector<int64_t>& v) { return ops::HostToDevice(torch::tensor(v, torch::kLong), dev); };
  std::optional<profile::Scope> corr_scope(std::in_place, "corr");
  // The edge set's index tensors (EdgeIndex): made when ii, jj differ from the last call's, else reused.
  EdgeIndex& ex = edge_index_;
  auto same = [](const at::Tensor& a, const at::Tensor& b) {
    return a.defined() && a.numel() == b.numel() && a.scalar_type() == at::kLong && b.scalar_type() == at::kLong &&
           b.is_cpu() && b.is_contiguous() &&
           std::equal(a.data_ptr<int64_t>(), a.data_ptr<int64_t>() + a.numel(), b.data_ptr<int64_t>());
  };
  if (!(same(ex.ii, ii) && same(ex.jj, jj) && ex.device == dev)) {
    ex = EdgeIndex();
    ex.device = dev;
    ex.ii = ii.to(at::kCPU, at::kLong).contiguous().clone();
    ex.jj = jj.to(at::kCPU, at::kLong).contiguous().clone();
    ex.ii_dev = ops::HostToDevice(ii, dev);
  }
  std::optional<ops::AltCorrPyramid> alt;
  at::Tensor li_dev, lj_dev;
  if (on_the_fly > 0) {
    if (!ex.li.defined()) {
      // Local frame table: left fmaps of every referenced slot, then right fmaps of stereo sources.
      std::map<int64_t, int64_t> left, right;
      std::vector<int64_t> order_l, order_r, li(static_cast<size_t>(e)), lj(static_cast<size_t>(e));
      auto iia = ii.accessor<int64_t, 1>();
      auto jja = jj.accessor<int64_t, 1>();
      auto add = [&](std::map<int64_t, int64_t>& m, std::vector<int64_t>& ord, int64_t s) {
        auto it = m.find(s);
        if (it != m.end()) return it->second;
        m[s] = int64_t(ord.size());
        ord.push_back(s);
        return int64_t(ord.size()) - 1;
      };
      for (int64_t k = 0; k < e; ++k) li[size_t(k)] = add(left, order_l, iia[k]);
      for (int64_t k = 0; k < e; ++k)
        if (iia[k] != jja[k]) lj[size_t(k)] = add(left, order_l, jja[k]);
      for (int64_t k = 0; k < e; ++k)
        if (iia[k] == jja[k]) lj[size_t(k)] = -1 - add(right, order_r, iia[k]);
      const int64_t nl = int64_t(order_l.size());
      for (auto& v : lj)
        if (v < 0) v = nl + (-1 - v);
      ex.left = idx(order_l);
      if (!order_r.empty()) ex.right = idx(order_r);
      ex.li = idx(li);
      ex.lj = idx(lj);
    }
    std::vector<at::Tensor> fm{buffer.Feature("fmap").index_select(0, ex.left)};
    if (ex.right.defined()) fm.push_back(buffer.Feature("fmap_right").index_select(0, ex.right));
    auto fmaps = at::cat(fm, 0).to(at::kFloat).unsqueeze(0);
    alt.emplace(fmaps, on_the_fly, opt.corr_radius, corr_half_);
    li_dev = ex.li;
    lj_dev = ex.lj;
  }

  auto& net = state.at(0);
  auto& dyn_flow = state.at(1);
  auto& mask_logits = state.at(2);
  if (!update_grid_.defined() || update_grid_.size(0) != h || update_grid_.size(1) != w ||
      update_grid_.device() != coords1.device() || update_grid_.dtype() != o.dtype())
    update_grid_ = geo::CoordsGrid(h, w, o);  // never written in place
  const auto& coords0 = update_grid_;
  auto c1 = coords1.to(o.dtype());
  auto prev = prev_target.to(o.dtype());
  const auto& ii_dev = ex.ii_dev;
  auto update = net_->update();
  // The per-edge inputs of edges [s, s + n): the correlation lookup at coords1 + F_d and the motion and dynamic
  // features (narrowed views of the state, so the whole range is the unchunked computation); the context features
  // are read with the network (the "net" profile stage, as before).
  struct Inputs {
    at::Tensor corr, motion, dyn;
  };
  auto part = [&](const at::Tensor& t, int64_t s, int64_t n) { return n == e ? t : t.narrow(0, s, n); };
  auto inputs = [&](int64_t s, int64_t n) {
    auto static_flow = part(c1, s, n) - coords0;
    auto optical_flow = static_flow + part(dyn_flow, s, n);
    Inputs in;
    auto coords = (coords0 + optical_flow).unsqueeze(0);
    // Level-major channels: the on-the-fly levels 0..on_the_fly-1, then the stored ones.
    std::vector<at::Tensor> blocks;
    if (alt) blocks.push_back(alt->Lookup(coords, part(li_dev, s, n), part(lj_dev, s, n)));
    if (stored > 0) {
      std::vector<at::Tensor> levels;
      for (size_t l = 3; l < state.size(); ++l) levels.push_back(part(state[l], s, n));
      blocks.push_back(ops::CorrPyramid::FromLevels(std::move(levels), opt.corr_radius, 1, on_the_fly).Lookup(coords));
    }
    in.corr = blocks.size() == 1 ? blocks[0] : at::cat(blocks, 2);
    in.motion =
        at::cat({optical_flow, part(prev, s, n) - part(c1, s, n)}, -1).permute({0, 3, 1, 2}).clamp(-64.0, 64.0);
    in.dyn = at::cat({static_flow.clamp(-64.0, 64.0), at::sigmoid(part(mask_logits, s, n))}, -1)
                 .permute({0, 3, 1, 2});
    return in;
  };
  // Takes the inputs by value: a chunk's correlation volume is freed when its network pass returns.
  // The network under autocast (SlamOptions::amp); its inputs (the lookup, the motion features) are fp32.
  auto run = [&](int64_t s, int64_t n, Inputs in) {
    auto inp = buffer.Feature("inp").index_select(0, part(ii_dev, s, n)).to(net_dtype_);
    // SetNetDtype: the network's inputs in its dtype (no-ops in float32).
    in.corr = in.corr.to(net_dtype_);
    in.motion = in.motion.to(net_dtype_);
    in.dyn = in.dyn.to(net_dtype_);
    ops::AutocastGuard autocast(dev.type(), amp_);
    // SlamOptions::cuda_graphs: the cache replays this shape's graph (or runs eagerly: under autocast, beyond its
    // bounds); its outputs are clones, so the state below may keep them across updates.
    if (graphs_)
      return graphs_->ForwardEdges(part(net, s, n).unsqueeze(0).to(net_dtype_), inp.unsqueeze(0), in.corr,
                                   in.motion.unsqueeze(0), in.dyn.unsqueeze(0));
    return update->ForwardEdges(part(net, s, n).unsqueeze(0).to(net_dtype_), inp.unsqueeze(0), in.corr,
                                in.motion.unsqueeze(0), in.dyn.unsqueeze(0));
  };
  // The edge chunk (UpdateModule::SetEdgeChunk / SetEdgePixels) bounds the correlation volume and the context
  // features as well as the network's activations: each chunk's inputs are computed just before the network runs
  // on them, and its outputs are written into the [1, E, ...] results. Chunked, the lookups run inside the "net"
  // stage (interleaved with the network); "corr" is then the pyramid alone.
  const int64_t k = update->ChunkFor(e, h, w);
  net::UpdateOutput up;
  std::optional<profile::Scope> net_scope;
  if (k >= e) {
    auto in = inputs(0, e);
    corr_scope.reset();
    net_scope.emplace("net");
    up = run(0, e, std::move(in));
  } else {
    corr_scope.reset();
    net_scope.emplace("net");
    for (int64_t s = 0; s < e; s += k) {
      const int64_t n = std::min(k, e - s);
      auto got = run(s, n, inputs(s, n));
      if (s == 0) {  // the [1, E, ...] results, in the chunk's dtype and device
        auto whole = [&](const at::Tensor& t) {
          auto sz = t.sizes().vec();
          sz[1] = e;
          return at::empty(sz, t.options());
        };
        up.net = whole(got.net);
        up.delta = whole(got.delta);
        up.weight = whole(got.weight);
        up.dyn_flow = whole(got.dyn_flow);
        up.mask_delta = whole(got.mask_delta);
      }
      up.net.narrow(1, s, n).copy_(got.net);
      up.delta.narrow(1, s, n).copy_(got.delta);
      up.weight.narrow(1, s, n).copy_(got.weight);
      up.dyn_flow.narrow(1, s, n).copy_(got.dyn_flow);
      up.mask_delta.narrow(1, s, n).copy_(got.mask_delta);
    }
  }
  // The host ii: the graph aggregation finds its unique frames on the host (no device synchronisation).
  {
    ops::AutocastGuard autocast(dev.type(), amp_);
    up.agg = update->Aggregate(up.net, ii.device().is_cpu() ? ii : ii_dev);
  }
  // Back to float32 for the state and the factor graph (no-ops without autocast; the hidden state already is).
  net = F32(up.net[0]);
  if (opt.dynamic_branch) {
    dyn_flow = F32(up.dyn_flow[0]);
    mask_logits = mask_logits + F32(up.mask_delta[0]);
  }
  UpdateResult r;
  r.target = c1 + F32(up.delta[0]);
  auto m = opt.dynamic_branch ? at::sigmoid(mask_logits) : at::ones_like(mask_logits);
  r.weight = ba::MaskedWeight(F32(up.weight[0]), m, eta_mask_);
  r.eta = at::zeros({buffer.capacity(), h, w}, o).index_copy(0, up.agg.frames, 0.2 * F32(up.agg.eta[0]));
  r.mask = m.mean(-1);
  return r;
}

}  // namespace slam
}  // namespace d3flow
