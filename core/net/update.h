// The dynamic update module (paper Fig. 2 / §3.3) built on DROID's UpdateModule: correlation and motion encoders,
// ConvGRU with DROID's global-context gate, heads for the static-flow residual r_s, confidence w, dynamic flow F_d
// and mask increment dM_d, and GraphAgg (damping eta, convex-upsampling mask).
//
// State-dict names shared with DROID (droid_net.py): corr_encoder.{0,2}, flow_encoder.{0,2}, gru.{convz,convr,
// convq,w,convz_glo,convr_glo,convq_glo}, delta.{0,2}, weight.{0,2}, agg.{conv1,conv2,eta.0,upmask.0}.
// New in D3Flow: dyn_encoder.{0,2} (static flow F_s and mask M_d -> 64 features added to the flow_encoder
// output; LoadDroidStateDict zeroes its last conv so a DROID-initialised model starts as DROID), dyn_flow.{0,2} (F_d) and
// mask.{0,2} (dM_d). The weight head returns logits: DROID's Sigmoid moves into w_d = sigmoid(w - (1 - M_d) eta).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

namespace d3flow {
namespace net {

constexpr int64_t kHiddenDim = 128;
constexpr int64_t kUpsampleFactor = 8;
constexpr int64_t kUpmaskChannels = 8 * 8 * 9;

// DROID's GradientClip (modules/clipping.py): identity forward; backward zeroes NaNs and clamps to +-0.01.
class GradientClipImpl : public torch::nn::Module {
 public:
  at::Tensor forward(const at::Tensor& x);
};
TORCH_MODULE(GradientClip);

// ConvGRU(h_planes, i_planes) with the global-context gate: glo = mean_hw(sigmoid(w(h)) * h) is added (through
// 1x1 convs) to the z, r, q pre-activations.
class ConvGRUImpl : public torch::nn::Module {
 public:
  ConvGRUImpl(int64_t h_planes, int64_t i_planes);
  // net: [B', h, H, W]; inputs: tensors [B', *, H, W] whose channels sum to i_planes. Returns the new net.
  at::Tensor forward(const at::Tensor& net, const std::vector<at::Tensor>& inputs);

 private:
  torch::nn::Conv2d convz_{nullptr}, convr_{nullptr}, convq_{nullptr}, w_{nullptr};
  torch::nn::Conv2d convz_glo_{nullptr}, convr_glo_{nullptr}, convq_glo_{nullptr};
};
TORCH_MODULE(ConvGRU);

struct GraphAggOutput {
  at::Tensor eta;     // [B, M, h, w] damping (0.01 * softplus) for the M = |unique(ii)| frames, sorted by id
  at::Tensor upmask;  // [B, M, 576, h, w] convex-upsampling logits
  at::Tensor frames;  // [M] int64 the sorted unique frame ids of ii
  at::Tensor inverse;  // [E] int64 position of ii[e] in frames
};

class GraphAggImpl : public torch::nn::Module {
 public:
  GraphAggImpl();
  // net: [B, E, 128, h, w] hidden states of the edges; ii: [E] int64 source frames (any device). edge_chunk > 0:
  // conv1 and the scatter over the source frames run over at most that many edges at a time, accumulated into the
  // [B, M, 128, h, w] sum (the same outputs up to float summation order; conv1's O(E) activation becomes one
  // chunk's); 0 = all edges at once.
  GraphAggOutput forward(const at::Tensor& net, const at::Tensor& ii, int64_t edge_chunk = 0);

 private:
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::Sequential eta_{nullptr}, upmask_{nullptr};
};
TORCH_MODULE(GraphAgg);

struct UpdateOutput {
  at::Tensor net;         // [B, E, 128, h, w] new hidden state
  at::Tensor delta;       // [B, E, h, w, 2] static-flow residual r_s (pixels at 1/8 resolution)
  at::Tensor weight;      // [B, E, h, w, 2] confidence logits w
  at::Tensor dyn_flow;    // [B, E, h, w, 2] dynamic flow F_d (assigned, not accumulated)
  at::Tensor mask_delta;  // [B, E, h, w, 2] increment of the mask logits
  GraphAggOutput agg;  // left empty by UpdateModule::ForwardEdges
};

class UpdateModuleImpl : public torch::nn::Module {
 public:
  explicit UpdateModuleImpl(int64_t corr_channels = 196);
  // net, inp: [B, E, 128, h, w]; corr: [B, E, corr_channels, h, w]; motion: [B, E, 4, h, w] = (F_o, target -
  // coords) clamped to +-64 (DROID's flow_encoder input with F_o in place of the static flow); dyn: [B, E, 4, h, w]
  // = (F_s clamped to +-64, M_d); ii: [E] int64. All float tensors share dtype and device.
  // The per-edge part (ForwardEdges) over chunks of ChunkFor(E, h, w) edges, then Aggregate on the joined hidden
  // state. Carries autograd (training).
  UpdateOutput forward(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                       const at::Tensor& motion, const at::Tensor& dyn, const at::Tensor& ii);
  // The per-edge part alone (encoders, GRU, heads) over the n edges it is given, in one pass (no chunking here):
  // inputs as forward's with n in place of E; returns net, delta, weight, dyn_flow, mask_delta over those n edges
  // and an empty agg. Every edge's result depends on that edge's inputs only, so a caller may run the edges in
  // chunks (NetUpdateOperator computes each chunk's correlation and features just before it).
  UpdateOutput ForwardEdges(const at::Tensor& net, const at::Tensor& inp, const at::Tensor& corr,
                            const at::Tensor& motion, const at::Tensor& dyn);
  // GraphAgg over the joined new hidden state net [B, E, 128, h, w] with ii [E], conv1 + scatter over chunks of
  // ChunkFor(E, h, w) edges.
  GraphAggOutput Aggregate(const at::Tensor& net, const at::Tensor& ii);
  // Inference memory: run the per-edge part (encoders, GRU, heads) and GraphAgg's conv1 + scatter over at most
  // `edges` edges at a time (0 = all at once). Every edge's computation is independent of the others there, so the
  // outputs are the same up to float summation order; only GraphAgg's per-frame sum needs all edges and is
  // accumulated chunk by chunk. NetUpdateOperator also computes the correlation lookup and the per-edge inputs one
  // chunk at a time, so the transient O(E) memory of an update (corr [E, 196, h, w], the context features, the
  // activations) becomes one chunk's; what stays O(E) is the hidden state (old and new) and the small per-edge
  // outputs. The SLAM's peak GPU memory at 240x808 is the update over the frontend's or the backend's edges.
  // Throws InvalidArgument for < 0.
  void SetEdgeChunk(int64_t edges);
  int64_t edge_chunk() const { return edge_chunk_; }
  // The chunk by size instead: at most `edge_pixels` edges x h x w at a time (max(1, edge_pixels / (h w)) edges;
  // the smaller chunk when both are set; 0 = off). Throws InvalidArgument for < 0.
  void SetEdgePixels(int64_t edge_pixels);
  int64_t edge_pixels() const { return edge_pixels_; }
  // The number of edges the per-edge part runs at a time for E edges on an h x w grid (E when nothing is set).
  int64_t ChunkFor(int64_t e, int64_t h, int64_t w) const;
  // Zeroes dyn_encoder's last conv: the module then ignores (F_s, M_d) and behaves as DROID's.
  void ZeroDynamicEncoderOutput();
  // Zeroes the last convolution of the dynamic-flow and mask heads: F_d = 0 and mask_delta = 0 until training moves
  // them (D3FlowNetOptions::zero_init_dynamic_heads).
  void ZeroDynamicHeads();

 private:
  torch::nn::Sequential corr_encoder_{nullptr}, flow_encoder_{nullptr}, dyn_encoder_{nullptr};
  torch::nn::Sequential weight_{nullptr}, delta_{nullptr}, dyn_flow_{nullptr}, mask_{nullptr};
  ConvGRU gru_{nullptr};
  GraphAgg agg_{nullptr};
  int64_t edge_chunk_ = 0;
  int64_t edge_pixels_ = 0;
};
TORCH_MODULE(UpdateModule);

}  // namespace net
}  // namespace d3flow
