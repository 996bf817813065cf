// The "update operator" the SLAM is built around: given frame-graph edges (ii, jj) over the frame buffer and the
// current poses/disparities, it returns target coordinates, DBA weights w_d (already mask-weighted) and damping.
//
// Two implementations: NetUpdateOperator (core/slam/net_operator.h, D3FlowNet's update module, learned) and
// OracleUpdateOperator (core/slam/oracle.h, ground-truth correspondences for tests and upper bounds).
//
// Resolution and units: everything lives on the 1/8-resolution grid (h = H/8, w = W/8) whose pixel (x, y)
// corresponds to full-resolution pixel (8x, 8y) -- consistent with intrinsics / 8. Coordinates and flows are in
// 1/8-resolution pixels; a target is an absolute coordinate (column, row) in frame jj.
// Stereo edges have ii == jj: their target frame is the RIGHT image of frame ii (relative pose: the baseline).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

namespace d3flow {
namespace slam {

class FrameBuffer;

// One input frame at the working resolution (H, W multiples of 8).
struct FrameInput {
  int64_t index = 0;        // frame number in the sequence (0-based, strictly increasing over Track calls)
  double timestamp = 0;     // seconds, strictly increasing
  at::Tensor image;         // [3, H, W] uint8 RGB (or float 0..255), any device
  at::Tensor image_right;   // [3, H, W] right image of a rectified stereo pair (stereo mode), else undefined
  at::Tensor depth;         // [H, W] float metres, 0 = invalid (RGB-D mode), else undefined
  double fx = 0, fy = 0, cx = 0, cy = 0;  // pinhole intrinsics in full-resolution pixels
};

// Whatever an operator computes per frame before the motion filter decides (network features, or nothing).
struct EncodedFrame {
  int64_t index = 0;
  std::vector<at::Tensor> tensors;  // operator-defined, per-frame (no batch dimension)
};

// What a new edge's operator state keeps of its correlation (UpdateOperator::InitEdges; GraphConfig::corr: the
// frontend's edges, SlamOptions::frontend_corr resolved): nothing (kAlt: each update computes it on the fly from the
// frames' feature maps), the edge's whole all-pairs volume pyramid (kVolume: each update only looks it up), or its
// levels 1..L-1 (kHybrid: level 0, ~75 % of the volume's memory but ~25 % of the on-the-fly work, stays on the fly).
enum class EdgeCorr { kAlt, kVolume, kHybrid };

// Per-edge state the factor graph keeps for the operator (GRU hidden state, cached oracle targets, ...):
// every tensor has the edges as its first dimension; the graph index_selects / concatenates them as edges come
// and go and never looks inside.
using EdgeState = std::vector<at::Tensor>;

struct UpdateResult {
  at::Tensor target;  // [E, h, w, 2] absolute target coordinates in frame jj (1/8-resolution pixels)
  at::Tensor weight;  // [E, h, w, 2] w_d = sigmoid(w - (1 - M_d) eta_mask), >= 0 (0 = ignore)
  at::Tensor eta;     // [S, h, w] depth damping per buffer slot (S = buffer capacity; 0 for non-sources)
  at::Tensor mask;    // [E, h, w] M_d in [0, 1] (1 = static) of the edge's source pixels
};

class UpdateOperator {
 public:
  virtual ~UpdateOperator() = default;
  virtual std::string name() const = 0;

  // Per-frame work done once when the frame arrives (features). f has passed Slam's validation.
  virtual EncodedFrame Encode(const FrameInput& f) = 0;
  // Stores an encoded frame's data into buffer slot `slot` (features the operator reads later).
  virtual void Store(const EncodedFrame& e, FrameBuffer& buffer, int64_t slot) = 0;
  // What of an encoded frame the trajectory filler needs once the frame is the target of its edges (ii = the
  // neighbouring keyframes, jj = this frame): the Slam keeps it on the host for the filler (SlamOptions::
  // filler_cache_mb) instead of re-reading and re-encoding the frame. Store must accept it (undefined tensors are
  // left out). Default: all of it.
  virtual EncodedFrame ForFiller(const EncodedFrame& e) const { return e; }
  // The motion filter's measure: mean flow magnitude (1/8-resolution pixels) of the new frame `e` against the
  // frame in buffer slot `ref_slot`, assuming no motion (DROID: |delta| of one GRU pass at coords0).
  virtual double MotionMagnitude(const FrameBuffer& buffer, int64_t ref_slot, const EncodedFrame& e) = 0;

  // New per-edge state for edges (ii, jj) (slots; CPU int64 [E]). corr (GraphConfig::corr: the frontend's edges
  // under SlamOptions::frontend_corr = "volume" | "hybrid"; EdgeCorr::kAlt elsewhere): kVolume / kHybrid make the
  // state also keep what Update needs to look up the edges' correlation (or its levels 1..L-1) without recomputing
  // it (the network: each edge's all-pairs volume pyramid, ops::CorrPyramid's levels); an operator without a
  // correlation ignores it.
  virtual EdgeState InitEdges(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                              EdgeCorr corr) = 0;
  // One update over edges (ii, jj) [E] (CPU int64). coords1: [E, h, w, 2] induced coordinates of the current
  // (poses, disps) (stereo edges: into the right image); prev_target: [E, h, w, 2] the previous targets (coords1
  // for new edges). `state` holds these edges' rows; an entry the update changes is REPLACED by a new tensor
  // (state[k] = ...), never written in place: the graph copies back only the entries that are no longer the tensors
  // it passed in (read-only entries such as stored correlation volumes cost nothing), and over all of its edges it
  // passes its own state.
  virtual UpdateResult Update(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                              const at::Tensor& coords1, const at::Tensor& prev_target, EdgeState& state) = 0;
};

// Index helpers shared by the graph and the operators.
// Selects rows `idx` (CPU int64) of every tensor of the state (moved to each tensor's device).
EdgeState SelectEdges(const EdgeState& s, const at::Tensor& idx);
// Concatenates two states (either may be empty).
EdgeState ConcatEdges(const EdgeState& a, const EdgeState& b);

}  // namespace slam
}  // namespace d3flow
