// Options of the SLAM system and the per-dataset presets (DROID-SLAM's public defaults, docs/architecture.md §6).
//
// Units: every threshold is a mean flow magnitude in pixels of the 1/8-resolution grid (as in DROID, whose
// motion filter and frame distance work on the 1/8 feature maps); windows and radii count keyframes.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/geometry/pose.h"
#include "core/slam/mode.h"

namespace d3flow {
namespace slam {

enum class Preset { kDemo, kTum, kEuroc, kTartanAir, kEth3d };
Preset ParsePreset(const std::string& s);  // demo | tum | euroc | tartanair | eth3d
std::string ToString(Preset p);

// The keyframe poses while tracking (SlamOptions::on_track): every keyframe so far (evicted ones included), by
// increasing frame index, with its current T_cw (tx ty tz qx qy qz qw, the SLAM's scale: monocular runs are
// rescaled once more by Finish). Empty until the map is initialised (the poses are identity before).
struct TrackedKeyframes {
  int64_t frames_tracked = 0;    // Track calls so far (this frame included)
  int64_t last_frame_index = 0;  // FrameInput::index of this frame
  bool initialized = false;
  std::vector<int64_t> frame_index;
  std::vector<double> timestamps;
  std::vector<geo::Pose7> poses_cw;
};

struct SlamOptions {
  Mode mode = Mode::kMono;
  // Motion filter and keyframes.
  double filter_thresh = 2.4;     // a frame becomes a keyframe candidate when its mean flow exceeds this, > 0
  // Update iterations of the motion filter's flow estimate, >= 1. 1 = DROID: |delta| of one update from rest. k > 1
  // iterates the update k times on the one edge (coords1 += delta, as RAFT; no BA) and measures |coords1 - coords0|:
  // for a network whose first update is short (the bundled model's saturates near 1 px, models/README.md) the
  // statistic then grows with the motion. Only the network operator reads it (the oracle's flow is exact).
  int64_t filter_iters = 1;
  int64_t warmup = 8;             // keyframes collected before initialisation, >= 3
  double beta = 0.3;              // frame distance = beta |full flow| + (1 - beta) |translation-only flow|, [0, 1]
  double keyframe_thresh = 4.0;   // keyframe t-2 is removed when its distance to t-3 is below this, >= 0
  // Frontend (sliding window).
  double frontend_thresh = 16.0;  // max frame distance of a proximity edge, > 0
  int64_t frontend_window = 25;   // proximity edges reach back this many keyframes, >= 1
  int64_t frontend_radius = 2;    // always connect keyframes within this distance, >= 0
  int64_t frontend_nms = 1;       // non-maximum suppression radius of proximity edges, >= 0
  int64_t frontend_max_age = 25;  // edges older than this many updates become inactive, >= 1
  int64_t frontend_iters1 = 4;    // updates per new keyframe, >= 1
  int64_t frontend_iters2 = 2;    // further updates when the keyframe is kept, >= 0
  int64_t ba_steps = 2;           // DBA steps per update, >= 1
  double frontend_lm = 1e-4, frontend_ep = 0.1;
  // Initial pose of a new keyframe: 0 = the previous keyframe's (DROID); d > 0 = a damped constant-velocity
  // prediction (DPVO's motion model, damping 0.5): the motion between the two previous keyframes, scaled by d and
  // by the ratio of the frame-index gaps (capped at 2), applied to the previous pose. In [0, 1].
  double motion_damping = 0.0;
  // Backend (global BA over the buffer at the end).
  bool backend = true;
  double backend_thresh = 22.0;   // > 0
  int64_t backend_radius = 2;     // >= 0
  int64_t backend_nms = 3;        // >= 0
  int64_t backend_steps1 = 7;     // DROID runs backend(7) then backend(12); 0 disables a pass
  int64_t backend_steps2 = 12;
  int64_t backend_chunk = 8;      // source keyframes per GRU chunk (bounds the memory of the update), >= 1
  double backend_lm = 1e-5, backend_ep = 1e-2;
  // Trajectory filler for non-keyframes.
  bool filler = true;             // motion-only refinement (else SE3 interpolation only)
  int64_t filler_batch = 16;      // >= 1
  int64_t filler_iters = 6;       // >= 1
  // Host memory (MiB) for what the filler needs of each tracked frame (UpdateOperator::ForFiller: the network's
  // feature map, in the frame buffer's dtype), kept when the frame is encoded for the motion filter, so the filler
  // neither re-reads nor re-encodes the non-keyframes; frames beyond the budget go through the FrameProvider as
  // before. The poses do not depend on it (the same features either way). 0 = off, >= 0.
  int64_t filler_cache_mb = 2048;
  // The filler scales the weights of a keyframe pixel by min(1, info / filler_info_thresh), info = the pixel's
  // summed weight over the keyframe edges of the latest DBA that updated that keyframe's depths
  // (FrameBuffer::depth_info): a pixel no keyframe edge constrained keeps its initial depth and must not pull the
  // non-keyframe poses. In units of one full-confidence edge (weight 1). 0 = off (DROID), >= 0.
  double filler_info_thresh = 0.1;
  // Memory.
  // Each update runs over at most this many edges at a time (net::UpdateModule::SetEdgeChunk): the correlation
  // lookup ([E, 196, h, w]) and the per-edge inputs, the update network's activations and GraphAgg's conv1 +
  // scatter are then one chunk's, not O(E) (the same outputs up to float summation order; what stays O(E) is the
  // edges' hidden state, old and new). The peak GPU memory at 240x808 is an update over the frontend's or the
  // backend's edges. 0 = all edges at once (default), >= 0. Only the network operator reads it.
  int64_t operator_edge_chunk = 0;
  // The same by size: at most this many edge-pixels of the 1/8 grid at a time (edges x h/8 x w/8; chunk =
  // max(1, budget / (h/8 x w/8)), and the smaller of the two when both are set). One value then leaves the small
  // sizes whole and chunks the large ones: 76800 (64 edges at 240x320) keeps the frontend's 48 edges whole at
  // 240x320 and runs 25 at a time at 240x808. 0 = off (default), >= 0.
  int64_t operator_edge_pixels = 0;
  int64_t max_keyframes = 512;    // buffer slots; the oldest keyframes are evicted beyond this, >= frontend_window + 8
  bool keep_keyframe_depths = true;  // keep evicted keyframes' 1/8 depths for the outputs (CPU, ~h*w*9 bytes each)
  // Stereo / RGB-D.
  double baseline = 0.0;          // metres, right camera = left shifted +baseline along x; > 0 in stereo mode
  double depth_weight = 100.0;    // RGB-D: weight of the sensor depth prior per pixel, > 0
  // Compute.
  std::string device = "cpu";     // "cpu" | "cuda" | "cuda:N"
  int64_t height = 0, width = 0;  // working resolution (multiples of 8); 0 = take the first frame's
  // Inference precision of the network (encoders + update network run under autocast): "off" (fp32, default) |
  // "fp16" (CUDA only) | "bf16" (CUDA; on the CPU for tests, slow). The geometry stays fp32 either way: the
  // correlation volume and its lookup, induced coordinates, the DBA, poses and disparities, and the operator's
  // outputs to the factor graph (targets, weights, damping, masks) and the GRU hidden state are float32
  // (docs/model.md "Inference precision"). Only the network operator reads it (NetUpdateOperator::SetAmp; the
  // evaluator's MakeOperator passes it, as operator_edge_chunk).
  std::string amp = "off";
  // Induced coordinates and frame distances of the factor graph on CUDA (no autograd) through the fused kernel of
  // core/ba/induced_coords.h (one launch instead of ~700 ATen ops per call; issue 18), same numbers to rounding.
  // true, the default since session 26 (its CUDA tests passed on an H200, and it was faster in every side-by-side
  // row, docs/benchmarks.md "Session 26"); false: geo::ProjectiveTransform as before (the A/B path). The CPU always
  // takes geo::ProjectiveTransform.
  bool fused_projection = true;
  // The update network's per-edge pass (the frontend's and backend's updates, per edge chunk) through CUDA graphs
  // captured once per input shape and replayed (net::UpdateGraphCache, core/net/update_graphs.h; issue 18: at
  // 240x320 that pass is bound by ~433 kernel launches per call, not by the GPU). Each call replays the graph of its
  // edge-count bucket (net::UpdateGraphOptions::edge_bucket, 16: the frontend's edge count changes from call to
  // call). Eager instead under amp != off, for more than 128 edges per call and beyond 32 shapes. CUDA only (Validate
  // refuses it on the CPU). false (the default; measured in session 26 with one graph per exact edge count and at
  // most 96 edges: no faster, 1.4 GB more; the buckets are not measured yet): the eager pass. Only the network operator reads it (NetUpdateOperator::
  // SetCudaGraphs; the evaluator's MakeOperator passes it, as amp).
  bool cuda_graphs = false;
  // The per-frame encoder pass of each new frame (feature and context encoders, from the uploaded image to the
  // float32 features) and the motion filter's flow estimate (its correlation, one or filter_iters update passes and
  // the mean flow, up to but excluding the host read of that mean: its one synchronisation stays outside) through
  // CUDA graphs captured on the first frame of a shape / dtype and replayed for the later frames (net::CallGraphCache,
  // core/net/call_graphs.h; issue 18: at 240x320 on an H100 the two are 4.8 ms / ~670 ATen ops and 2.7 ms / ~413 ops
  // per frame, bound by kernel launches). The outputs are clones of the graph's static outputs (the keyframe store and
  // the filler cache keep them). Eager instead under amp != off, and after a capture failure (logged once; the run
  // goes on). Respects net_dtype and channels_last. "auto" (the default since session 29; ResolvedEncoderGraphs):
  // on for a CUDA device with amp off, off otherwise -- measured on an H200 in session 29, faster in every
  // neighbouring pair (+0.4 to +1.1 fps at 240x320, +0.5 at 240x808), the same TUM ATE, +35 MB
  // (docs/benchmarks.md "Session 29") | "on" (CUDA only: Validate refuses it on the CPU) | "off": the eager passes.
  // Only the network operator reads it (NetUpdateOperator::SetEncoderGraphs; the evaluator's MakeOperator passes
  // ResolvedEncoderGraphs()).
  std::string encoder_graphs = "auto";
  // cuDNN's autotuner for the encoders' and the update network's convolutions (at::globalContext().
  // setBenchmarkCuDNN): each new input shape (the update network's edge count varies from call to call) is timed
  // once over cuDNN's algorithms and the fastest kept, instead of cuDNN's heuristic choice. PROCESS-WIDE: it is set
  // by eval::MakeOperator for a CUDA device and stays for every later run of the process. CUDA only (Validate
  // refuses it on the CPU). false (the default): the heuristic choice, as before. Issue 18: at 240x320 the update
  // network's and correlation's time grows with the pixel count (GPU work, not launches; docs/benchmarks.md
  // "Session 26").
  bool cudnn_benchmark = false;
  // The update's correlation lookup on float16 feature levels (ops::AltCorrPyramid's half storage; issue 18: the
  // lookup kernel is bound by its feature reads, 2.5 ms per update call at 240x320 on an H200). Level 0 holds the
  // same values as the float32 path (the frame buffer keeps the features as float16 on CUDA); the pooled levels
  // are rounded to float16 once. CPU and CUDA. false (the default): float32 levels.
  bool corr_half = false;
  // The network's own dtype for inference (issue 18): "auto" (the default: float16 on a CUDA device when amp is off,
  // else float32 -- ResolvedNetDtype) | "float32" | "float16" (CUDA only) | "bfloat16". Not autocast: the weights are
  // converted once when the operator is made and the network's inputs are cast to that dtype at each call (autocast
  // re-casts the weights and adds a cast per convolution at every call). The geometry stays float32 as under amp: the
  // correlation, the GRU hidden state between calls, the operator's outputs. An explicit dtype other than float32
  // excludes amp != off (Validate refuses the pair). Why float16 by default on CUDA (docs/benchmarks.md, session 28,
  // one H100): the update pass 3.27 -> 2.08 ms at 240x320 (7.85 -> 4.95 at 240x808), the SLAM 16.0 -> 17.2 fps at
  // 240x320, 7.1 -> 8.7 fps at 240x808 with the peak 5.0 -> 2.8 GB, TUM / KITTI ATE within the run-to-run spread.
  // On the CPU auto stays float32 (bfloat16 is faster only where the CPU has native bf16: opt in).
  std::string net_dtype = "auto";
  // The network's convolution weights in channels-last (NHWC) layout, so that cuDNN runs its convolutions in NHWC
  // (its tensor-core kernels' native layout) and hands NHWC activations on. CUDA only. false (default): NCHW.
  bool channels_last = false;
  // The frontend's DBA steps (all ba_steps of one bundle adjustment, with the virtual frames' re-tie) through CUDA
  // graphs captured once per shape and replayed (ba::StepGraphCache, core/ba/step_graphs.h; issue 18: ~450 ATen ops
  // per call, bound by kernel launches). Eager (the loop) beyond 256 edges and 64 shapes, and after a capture
  // failure (logged once; the run goes on). The backend's and the filler's BAs stay eager. CUDA only (Validate
  // refuses it on the CPU). false (the default; on an H100 it was slower, the shapes repeat too little: docs/slam.md):
  // the eager loop.
  bool ba_graphs = false;
  // The frontend's correlation (issue 18): "alt" recomputes it at every update from the frames' feature maps
  // (ops::AltCorrPyramid, built per update call); "volume" builds each frontend edge's all-pairs volume pyramid once
  // when the edge is added (ops::CorrPyramid, DROID-SLAM's frontend) and only looks it up at each update: the same
  // correlation to float rounding, for (h/8 w/8) * sum_l (h/8 >> l)(w/8 >> l) * 4 bytes per edge of memory
  // (FrontendVolumeBytesPerEdge: 7.6 MB at 240x320, 48 MB at 240x808 -- times the frontend's edges, ~50-130), and
  // corr_half does not apply to it. "hybrid": level 0 on the fly (the alt path's level 0: ops::AltCorrPyramid with
  // one level, ~25 % of alt's on-the-fly work; corr_half applies to it) and levels 1..3 stored per edge when it is
  // added (ops::CorrPyramid with first_level 1, built from the pooled target features), the two channel blocks
  // concatenated level-major: the same correlation as alt and volume to float rounding, for the volume's bytes less
  // level 0's (FrontendHybridBytesPerEdge: 1.8 MB at 240x320, 11.6 MB at 240x808 instead of 48 MB). Written and
  // tested on the CPU only; not measured on a GPU yet. "auto" (the default): volume where one edge's volume is at
  // most kAutoVolumeMaxBytesPerEdge (16 MiB: 240x320 and below), else alt (never hybrid). The frontend's graph and
  // its initialisation only: the backend's global BA and the trajectory filler keep "alt" (many edges). CPU and
  // CUDA. Measured on one H100 (docs/benchmarks.md, session 28): at 240x320 the corr stage 2.54 -> 0.62 ms per
  // update call and the SLAM +6-10 %; at 240x808 +20 % fps but a 6.2 GB frontend edge state (12.7 GB peak), over
  // issue 18's 4 GB: hence auto. Validate accepts auto | alt | volume | hybrid.
  std::string frontend_corr = "auto";
  // The DBA's no-grad steps (the frontend's and the backend's; the filler's motion-only BA is unchanged) through the
  // fused step of core/ba/fused_step.h (ba::Options::fused_step; issue 18: at 240x320 the steps are bound by ~450
  // ATen ops per call, 2.1 ms on an H100): on CUDA a few custom kernels per step (assembly, depth terms, Schur
  // blocks, the pose system with its Cholesky solve in one thread block per batch, the disparities, the pose update),
  // on the CPU the same arithmetic in host loops. Equal to the default path to rounding. false (the default): the
  // ATen step. CPU and CUDA; measured on the CPU only, the GPU timing is to come (docs/slam.md).
  bool dba_fused = false;
  // Optional observer, called at the end of every Slam::Track (same thread) with the keyframe poses so far; null =
  // off (nothing is copied). For live progress (the evaluation service's WatchJob); not part of Validate.
  std::function<void(const TrackedKeyframes&)> on_track;

  // Throws d3flow::InvalidArgument "Invalid configuration. SlamOptions::<field> = <v>. Violated constraint: ...".
  void Validate() const;

  // net_dtype with "auto" resolved: float16 on a CUDA device when amp is off, else float32; other values as they are.
  std::string ResolvedNetDtype() const;
  // encoder_graphs with "auto" resolved: true on a CUDA device when amp is off (the graphs run eagerly under amp
  // anyway), else false; "on" / "off" as they are.
  bool ResolvedEncoderGraphs() const;
  // frontend_corr with "auto" resolved for the 1/8 grid h8 x w8: whether the frontend stores whole correlation
  // volume pyramids ("volume"; false for "hybrid", which stores levels 1..3 only).
  bool FrontendCorrVolume(int64_t h8, int64_t w8) const;
  // frontend_corr with "auto" resolved for the 1/8 grid h8 x w8: "alt" | "volume" | "hybrid".
  std::string ResolvedFrontendCorr(int64_t h8, int64_t w8) const;
};

// Bytes of one frontend edge's stored correlation volume pyramid (float32, 4 levels: ops::CorrPyramid) on the 1/8
// grid h8 x w8, and the largest that frontend_corr = "auto" stores.
int64_t FrontendVolumeBytesPerEdge(int64_t h8, int64_t w8, int64_t levels = 4);
// Bytes of what frontend_corr = "hybrid" stores per frontend edge: the volume pyramid's levels 1..levels-1 (float32)
// on the 1/8 grid h8 x w8, FrontendVolumeBytesPerEdge less level 0's (h8 w8)^2 * 4 (30x101: 11.6 MB, not 48 MB).
int64_t FrontendHybridBytesPerEdge(int64_t h8, int64_t w8, int64_t levels = 4);
constexpr int64_t kAutoVolumeMaxBytesPerEdge = int64_t(16) << 20;

// DROID's defaults for a dataset kind (frontend/backend thresholds, warm-up, beta); other fields untouched.
void ApplyPreset(Preset p, SlamOptions* o);
// The working resolution DROID uses for a dataset kind (H, W): TUM 240x320, EuRoC 320x512, TartanAir 384x512,
// otherwise the ~384x512 area keeping the aspect ratio of (h0, w0), multiples of 8.
void PresetResolution(Preset p, int64_t h0, int64_t w0, int64_t* h, int64_t* w);

}  // namespace slam
}  // namespace d3flow
