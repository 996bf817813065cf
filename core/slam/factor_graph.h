// The frame graph of the SLAM (DROID's FactorGraph): edges (ii, jj) between buffer slots with their operator
// state, proximity edges by frame distance with non-maximum suppression, edge ageing into "inactive" factors
// (their last targets/weights keep constraining the BA), keyframe removal, and the BA over a slot window.
//
// Stereo edges (i, i) and the RGB-D depth prior are realised in the BA by virtual frames: a frame rigidly tied to
// keyframe i by a fixed translation of B = 100 scene units along x, held fixed in each DBA step and re-tied after
// it. Its target for pixel p is where a point at the prior inverse depth d_s projects, so the residual is
// f/8 * B * (d - d_s): exact depth information with a pull on the keyframe pose of relative size (d / B)^2.
// A rectified stereo edge is exactly such a prior (x_r = x - f/8 b d, so d_s = (x - x_r) / (f/8 b), weight
// w_x (f/8 b)^2); the RGB-D prior uses the sensor depth with weight depth_weight. This keeps core/ba unchanged.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include <ATen/core/Tensor.h>

#include "core/ba/step_graphs.h"
#include "core/slam/frame_buffer.h"
#include "core/slam/options.h"
#include "core/slam/update_operator.h"

namespace d3flow {
namespace slam {

struct GraphConfig {
  Mode mode = Mode::kMono;
  double baseline = 0;         // stereo baseline (scene units = metres in stereo/RGB-D)
  double depth_weight = 100;   // RGB-D prior weight
  int64_t max_factors = 0;     // 0 = unlimited; with remove = true the oldest edges make room
  // > 0: motion-only BAs scale the weights of an edge's pixel p by min(1, depth_info[i](p) / depth_info_thresh)
  // (i = the edge's source slot, FrameBuffer::depth_info), so that pixels whose depth no earlier DBA constrained
  // do not pull the poses (the trajectory filler, SlamOptions::filler_info_thresh). 0 = off.
  double depth_info_thresh = 0;
  // InducedCoords / Distance on CUDA without autograd run the fused kernel of core/ba/induced_coords.h (one launch)
  // instead of geo::ProjectiveTransform's ~700 ATen ops (issue 18); same numbers to rounding. false: always the ATen
  // path (A/B comparison). CPU ignores it (always the ATen path). SlamOptions::fused_projection (default on since
  // session 26).
  bool fused_projection = true;
  // Ba's DBA steps (all `steps` of one call, with the virtual frames' re-tie) through CUDA graphs captured once per
  // shape and replayed (ba::StepGraphCache, core/ba/step_graphs.h; issue 18: the steps are bound by ~450 kernel
  // launches per call). Eager (the loop, unchanged) for motion-only BAs, on the CPU, in grad mode, beyond its
  // bounds and after a capture failure. false (the default): the loop, no cache. SlamOptions::ba_graphs (the
  // frontend's graph only).
  bool ba_graphs = false;
  // New edges' operator state also keeps their correlation volume pyramids (UpdateOperator::InitEdges' corr),
  // built once per edge and looked up by every update instead of recomputing the correlation: EdgeCorr::kVolume
  // (SlamOptions::frontend_corr = "volume") all levels, kHybrid ("hybrid") levels 1..L-1 with level 0 on the fly;
  // the frontend's graph only (the backend's and the filler's have many edges: (h w)^2 * 4/3 * 4 bytes each for the
  // whole pyramid, 7.7 MB at 240x320). kAlt (the default): the on-the-fly lookup.
  EdgeCorr corr = EdgeCorr::kAlt;
  // Ba's full DBA steps through ba::Options::fused_step (SlamOptions::dba_fused; motion-only BAs ignore it).
  bool dba_fused = false;
};

class FactorGraph {
 public:
  FactorGraph(FrameBuffer* buffer, UpdateOperator* op, const GraphConfig& cfg);

  int64_t num_edges() const { return int64_t(ii_.size()); }
  int64_t num_inactive() const { return int64_t(ii_inac_.size()); }
  const std::vector<int64_t>& ii() const { return ii_; }
  const std::vector<int64_t>& jj() const { return jj_; }

  // Adds edges not yet present (active or inactive). remove: drop the oldest edges beyond max_factors.
  void AddFactors(std::vector<int64_t> ii, std::vector<int64_t> jj, bool remove = false);
  // Removes the edges where mask[e]; store = keep them as inactive factors (target, weight).
  void RemoveFactors(const std::vector<bool>& mask, bool store);
  void RemoveOlderThan(int64_t max_age);
  void RemoveSourcesBelow(int64_t slot, bool store);
  // All pairs 0 < |i - j| <= r within [t0, t1) (both directions).
  void AddNeighborhood(int64_t t0, int64_t t1, int64_t r);
  // DROID's add_proximity_factors over sources [t0, n) and targets [t1, n): temporal edges within rad, the
  // closest pairs by frame distance (<= thresh) with NMS; stereo edges (i, i) for new sources.
  void AddProximity(int64_t t0, int64_t t1, int64_t rad, int64_t nms, double thresh, double beta, bool remove);
  // Removes keyframe slot ix from the graph and the buffer (edges renumbered).
  void RemoveKeyframe(int64_t ix);
  void Clear();

  // One update: the operator's pass over all active edges, then ba_steps DBA steps over slots [t0, t1) (earlier
  // slots fixed; t0 < 0: max(1, min(ii) + 1) as DROID; t1 < 0: buffer size). Inactive factors with both ends
  // >= t0 - 3 join the BA when use_inactive. motion_only: poses only (the filler). A BA that updates depths also
  // sets FrameBuffer::depth_info of its source slots (one index_add over the BA's weights, no sync).
  void Update(int64_t t0, int64_t t1, bool use_inactive, bool motion_only, double lm, double ep, int64_t ba_steps);
  // The backend's low-memory update: the operator runs on chunks of `chunk` source slots, then one BA over all.
  void UpdateLowMem(int64_t steps, int64_t chunk, double lm, double ep, int64_t ba_steps);

  // Frame distance (1/8-res px) of edges: mean over valid pixels of beta |flow| + (1 - beta) |translation-only
  // flow| of the current poses/disps; 1000 when fewer than 75% of the pixels are valid. CPU double [E].
  std::vector<double> Distance(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj, double beta,
                               bool bidirectional) const;
  // Induced coordinates [E, h, w, 2] of the current poses/disps (stereo edges: into the right image), and the
  // validity [E, h, w] if asked.
  at::Tensor InducedCoords(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj,
                           at::Tensor* valid = nullptr) const;
  // The DBA step graphs (GraphConfig::ba_graphs); null when off.
  const ba::StepGraphCache* ba_graphs() const { return ba_graphs_.get(); }
  // Bytes of the active edges' operator state (UpdateOperator's EdgeState), now and at its largest so far (after
  // each AddFactors; GraphConfig::corr = kVolume / kHybrid: mostly the stored volume levels).
  int64_t state_bytes() const;
  int64_t peak_state_bytes() const { return peak_state_bytes_; }
  // Forgets the per-edge-set index tensors that the update calls reuse (PassIndex, BaIndex, InactiveRows below):
  // the next update makes them afresh. Only for tests (the caches check their keys at every call).
  void DropIndexCaches();

 private:
  std::vector<double> DistanceOneWay(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj, double beta) const;
  void OperatorPass(const std::vector<int64_t>& sel);  // updates target_/weight_/state_ rows `sel`
  void Ba(const at::Tensor& target, const at::Tensor& weight, const std::vector<int64_t>& ii,
          const std::vector<int64_t>& jj, int64_t t0, int64_t t1, bool motion_only, double lm, double ep,
          int64_t steps);

  // Index tensors of one edge set, made on the first update call that uses it and reused by the next ones while
  // it does not change (issue 18: the ~4-6 frontend updates of one keyframe share their edges; every tensor made
  // from a host vector costs dispatcher ops and, on a GPU, a pinned copy). Each is keyed by the host index lists it
  // was made from, compared element by element at every call, so no edit of the graph can leave a stale entry;
  // they hold indices only, never values of the buffer or of the edges.
  struct PassIndex {  // OperatorPass over edges `sel`
    std::vector<int64_t> sel, si, sj;  // key: the selection and its edges' (source, target) slots
    at::Tensor tsel, tsel_dev;         // sel on the host and on the buffer's device
    at::Tensor ti, tj;                 // si, sj on the host (the operator's ii, jj)
    at::Tensor pi, pj;                 // si, sj on the device (InducedCoords)
    at::Tensor src, src_local;         // the sorted distinct sources, and each edge's position among them (device)
    at::Tensor src_count;              // [S, 1, 1] edges per source (the mean mask's divisor), buffer dtype
  };
  struct BaIndex {  // Ba over edges (ii, jj), window [t0, t1), RGB-D prior slots
    bool made = false;
    std::vector<int64_t> ii, jj, prior_slots;  // key, with the scalars below
    int64_t t0 = 0, t1 = 0, rows_in = 0;
    bool motion_only = false;
    at::Tensor rows, tsrc, srows, ps, ps_local, vsl, tie_x, vzeros, ti, tj, written;
    ba::StepPlan plan;
  };
  struct InactiveRows {  // Update's inactive rows (values: valid while target_inac_/weight_inac_ are these tensors)
    std::vector<int64_t> sel;
    at::Tensor of_target, of_weight;  // the tensors they were selected from (held: no address reuse)
    at::Tensor target, weight;
  };
  const PassIndex& PassIndexFor(const std::vector<int64_t>& sel);
  at::Tensor InducedCoordsOn(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj, const at::Tensor& ti,
                             const at::Tensor& tj, at::Tensor* valid) const;

  FrameBuffer* buf_;
  UpdateOperator* op_;
  GraphConfig cfg_;
  std::vector<int64_t> ii_, jj_, age_;
  EdgeState state_;
  at::Tensor target_, weight_;  // [E, h, w, 2]
  at::Tensor eta_;              // [C, h, w] last damping per slot
  std::vector<int64_t> ii_inac_, jj_inac_;
  at::Tensor target_inac_, weight_inac_;
  std::unique_ptr<ba::StepGraphCache> ba_graphs_;  // GraphConfig::ba_graphs; null = the eager loop
  int64_t peak_state_bytes_ = 0;
  mutable at::Tensor grid_;  // geo::CoordsGrid of the buffer's grid ([h, w, 2]), made by its first use, never written
  std::vector<PassIndex> pass_index_;  // the last few edge sets' (PassIndexFor), most recent first
  BaIndex ba_index_;
  InactiveRows inactive_rows_;
};

}  // namespace slam
}  // namespace d3flow
