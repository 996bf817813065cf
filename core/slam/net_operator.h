// The learned update operator: D3FlowNet's encoders and dynamic update module driven step by step by the SLAM
// (per-edge GRU state kept in the factor graph; on-the-fly "alt" correlation over the referenced frames only).
//
// Per update, for edges (ii, jj) with induced coordinates coords1 (core/net/d3flow_net.h, one iteration):
//   F_s = coords1 - coords0, F_o = F_s + F_d, corr = alt lookup at coords1 + F_d (stereo: in the right fmaps),
//   GRU -> r_s, w, F_d (assigned), dM_d (added to the edge's mask logits), eta (GraphAgg),
//   target = coords1 + r_s,  w_d = sigmoid(w - (1 - M_d) eta_mask),  eta_ba = 0.2 eta (DROID's factor graph).
// Features are stored in the frame buffer in its feature dtype (half on CUDA) and computed in float32.
//
// Inference precision (SetAmp, SlamOptions::amp): the encoders (ExtractFeatures) and the update network
// (encoders, ConvGRU, heads, GraphAgg) run under autocast with fp16 or bf16; the correlation pyramid and its
// lookups, the induced coordinates and everything handed back (targets, w_d, eta, M_d, the encoded features and the
// per-edge state: GRU hidden state, F_d, mask logits) are float32. The GRU's blend (1 - z) h + z q stays fp32 by
// type promotion because h is kept fp32, so the recurrence carried over an edge's updates does not accumulate
// half-precision rounding; only the convolution inputs and the gates are low precision.
#pragma once

#include <memory>
#include <string>

#include <c10/core/ScalarType.h>

#include "core/net/call_graphs.h"
#include "core/net/d3flow_net.h"
#include "core/net/update_graphs.h"
#include "core/slam/update_operator.h"

namespace d3flow {
namespace slam {

class NetUpdateOperator : public UpdateOperator {
 public:
  // net: an initialised or loaded D3FlowNet (moved to `device` and put in eval mode); stereo: also encode the
  // right images for (i, i) edges. eta_mask >= 0 replaces the network's eta_mask in w_d (0: the BA ignores M_d, the
  // inference-time "no mask" ablation); < 0 keeps the network's (paper: 10).
  NetUpdateOperator(net::D3FlowNet net, bool stereo, const std::string& device, double eta_mask = -1);
  std::string name() const override { return "d3flow-net"; }
  // Update iterations of MotionMagnitude (SlamOptions::filter_iters, >= 1; 1 = DROID's one update).
  void SetMotionIterations(int64_t iters);
  // The update network's edge chunk (SlamOptions::operator_edge_chunk; 0 = all edges at once).
  void SetEdgeChunk(int64_t edges) { net_->update()->SetEdgeChunk(edges); }
  // The chunk by size (SlamOptions::operator_edge_pixels; 0 = off).
  void SetEdgePixels(int64_t edge_pixels) { net_->update()->SetEdgePixels(edge_pixels); }
  // The inference precision (SlamOptions::amp): "off" (fp32, the default) | "fp16" (CUDA only) | "bf16". Throws
  // InvalidArgument naming SlamOptions::amp for other values and for fp16 on a CPU operator.
  void SetAmp(const std::string& amp);
  // The autocast dtype in use: ScalarType::Undefined (off), kHalf or kBFloat16.
  c10::ScalarType amp_dtype() const { return amp_; }
  // The update network's per-edge pass (each chunk's, under SetEdgeChunk / SetEdgePixels) through CUDA graphs
  // captured per input shape (SlamOptions::cuda_graphs; net::UpdateGraphCache: eager under autocast, beyond
  // `options`' bounds and in a build without CUDA). Off (default): the eager pass, and the graphs are dropped.
  // Throws InvalidArgument naming SlamOptions::cuda_graphs on a CPU operator.
  void SetCudaGraphs(bool on, net::UpdateGraphOptions options = {});
  bool cuda_graphs() const { return graphs_ != nullptr; }
  // The graph cache's counters (all zero when off).
  net::UpdateGraphStats graph_stats() const { return graphs_ ? graphs_->stats() : net::UpdateGraphStats{}; }
  // The per-frame encoder pass (Encode: from the uploaded images to the float32 features) and the motion filter's
  // flow estimate (MotionMagnitude up to its host read of the mean flow) through CUDA graphs captured on the first
  // call of a shape / dtype (SlamOptions::encoder_graphs; net::CallGraphCache: clones of the static outputs are
  // returned, eager under amp, after a capture failure and in a build without CUDA). Off (default): the eager
  // passes, and the graphs are dropped. Throws InvalidArgument naming SlamOptions::encoder_graphs on a CPU operator.
  void SetEncoderGraphs(bool on);
  // For the CPU tests: SetEncoderGraphs(true) without the device check, so that Encode and MotionMagnitude take the
  // graph path's functions, which the caches run eagerly on CPU tensors (net::CallGraphCache::EagerReason "cpu").
  void SetEncoderGraphFunctionsForTest() {
    encoder_graphs_ = std::make_unique<net::CallGraphCache>("encoder");
    motion_graphs_ = std::make_unique<net::CallGraphCache>("motion filter");
  }
  bool encoder_graphs() const { return encoder_graphs_ != nullptr; }
  // The two caches' counters (all zero when off).
  net::CallGraphStats encoder_graph_stats() const {
    return encoder_graphs_ ? encoder_graphs_->stats() : net::CallGraphStats{};
  }
  net::CallGraphStats motion_graph_stats() const {
    return motion_graphs_ ? motion_graphs_->stats() : net::CallGraphStats{};
  }
  // The update's correlation lookup reads float16 feature levels (SlamOptions::corr_half; ops::AltCorrPyramid's
  // half storage): pooled in float32, kept as float16, dot products in float32. Off (default): float32 levels.
  void SetCorrHalf(bool on) { corr_half_ = on; }
  // SlamOptions::net_dtype / channels_last: converts the network's weights to `dtype` ("float32" | "float16" |
  // "bfloat16"; float16 on CUDA only) and, with channels_last, its convolution weights to NHWC -- once, here; each
  // call then casts the network's inputs to that dtype (the outputs come back as float32, as under amp). Throws
  // InvalidArgument naming SlamOptions::<field> for a bad value, float16 or channels-last off CUDA, or a dtype
  // other than float32 together with amp.
  void SetNetDtype(const std::string& dtype, bool channels_last);
  c10::ScalarType net_dtype() const { return net_dtype_; }
  net::D3FlowNet& network() { return net_; }
  bool corr_half() const { return corr_half_; }

  EncodedFrame Encode(const FrameInput& f) override;
  void Store(const EncodedFrame& e, FrameBuffer& buffer, int64_t slot) override;
  // The feature map alone: the filler's frame is only ever an edge target (its context features are not read).
  EncodedFrame ForFiller(const EncodedFrame& e) const override;
  double MotionMagnitude(const FrameBuffer& buffer, int64_t ref_slot, const EncodedFrame& e) override;
  // The state per edge: {GRU hidden state [E, C, h, w], F_d [E, h, w, 2], mask logits [E, h, w, 2]}; with
  // corr = kVolume (SlamOptions::frontend_corr = "volume", the frontend's edges) followed by the edge's correlation
  // volume pyramid (ops::CorrPyramid's levels, float32 [E, h, w, h >> l, w >> l] for l = 0..corr_levels-1: frame
  // ii's fmap against frame jj's, the right fmap for stereo edges (i, i)), built once here and only looked up by
  // Update: (h w)^2 * 4/3 * 4 bytes per edge, 7.7 MB at 240x320; with corr = kHybrid ("hybrid") by its levels
  // l = 1..corr_levels-1 only (ops::CorrPyramid's first_level 1; level 0 is not even built): 1.8 MB at 240x320,
  // 11.6 MB at 240x808 (nothing is added for a 1-level network).
  EdgeState InitEdges(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                      EdgeCorr corr) override;
  // A state carrying all the volume levels (kVolume) is looked up in them (ops::CorrPyramid: the same correlation
  // as the on-the-fly path to float rounding; SetCorrHalf does not apply to it); one carrying levels 1.. (kHybrid)
  // takes level 0 from an on-the-fly one-level ops::AltCorrPyramid over the edges' frames (SetCorrHalf applies to
  // it) and levels 1.. from the state, concatenated level-major (the same channels); otherwise the on-the-fly
  // ops::AltCorrPyramid over the edges' frames (all levels) is built for the call.

  UpdateResult Update(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj, const at::Tensor& coords1,
                      const at::Tensor& prev_target, EdgeState& state) override;

 private:
  int64_t motion_iters_ = 1;
  net::D3FlowNet net_;
  bool stereo_;
  std::string device_;
  double eta_mask_;  // the eta of w_d actually used
  c10::ScalarType amp_ = c10::ScalarType::Undefined;  // autocast dtype of the network (Undefined: fp32)
  std::unique_ptr<net::UpdateGraphCache> graphs_;     // SetCudaGraphs(true); null = eager
  bool corr_half_ = false;                             // SetCorrHalf
  std::unique_ptr<net::CallGraphCache> encoder_graphs_, motion_graphs_;  // SetEncoderGraphs(true); null = eager
  at::Tensor image_mean_, image_std_;  // the encoder graph's normalisation [1, 1, 3, 1, 1] (device, net_dtype_)
  // The encoder pass from the device images [3, H, W] (1 or 2) to EncodedFrame::tensors (Encode's graph function).
  std::vector<at::Tensor> EncodeImages(const std::vector<at::Tensor>& images);
  // The motion filter's mean flow magnitude as a 0-dim float32 device tensor from the reference frame's fmap, net,
  // inp [C, h, w] (the buffer's rows), the new frame's fmap and the coordinate grid [h, w, 2] (MotionMagnitude's
  // graph function).
  at::Tensor MotionFlowMean(const at::Tensor& fmap_ref, const at::Tensor& net_ref, const at::Tensor& inp_ref,
                            const at::Tensor& fmap_new, const at::Tensor& grid);
  c10::ScalarType net_dtype_ = at::kFloat;             // SetNetDtype: the network's parameters and inputs
  at::Tensor grid_;  // MotionMagnitude's geo::CoordsGrid [h, w, 2], remade when the grid or the device changes
  at::Tensor update_grid_;  // Update's geo::CoordsGrid in the buffer's options, remade when they change
  // Update's index tensors of the last edge set (issue 18: the frontend's ~4-6 updates of a keyframe share their
  // edges): made from the host ii, jj, reused while the next call's ii, jj have the same values (compared at every
  // call). Indices only; the operator is used by one thread at a time (as graphs_ is).
  struct EdgeIndex {
    at::Tensor ii, jj;        // key: host int64 copies of the call's ii, jj, and the buffer's device
    c10::Device device = c10::Device(c10::kCPU);
    at::Tensor ii_dev;        // ii on the buffer's device
    at::Tensor left, right;   // the local frame table's slots (left fmaps, right fmaps of stereo sources; device)
    at::Tensor li, lj;        // each edge's frames in the local table (device)
  };
  EdgeIndex edge_index_;
};

}  // namespace slam
}  // namespace d3flow
