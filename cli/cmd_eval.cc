// `d3flow eval`: evaluate trajectories against ground truth (APE/RPE like evo_ape/evo_rpe) and print a table.
// d3flow-cli-requires: d3flow_evaluator
// (the dataset mode also needs d3flow_evaluator_slam, checked with D3FLOW_EVALUATOR_SLAM_AVAILABLE)
//
// Modes (one per invocation; the options struct below keeps one sub-struct per mode):
//   files:   --traj est.txt --gt gt.txt   evaluates trajectory files alone (evaluator/evaluate.h).
//   dataset: d3flow eval <folder | shard.h5 | synth:...> [--weights ckpt | --oracle] [--mode] [--preset] runs the
//            SLAM on every sequence (evaluator/slam_runner.h), evaluates it (Sim(3) mono, SE(3) stereo/RGB-D),
//            adds the classical ORB VO baseline row, prints one table and writes trajectories, plots, PLY with
//            --out. Compiled when d3flow_evaluator_slam exists (D3FLOW_EVALUATOR_SLAM_AVAILABLE).
#include <CLI/CLI.hpp>

#include <cstdio>
#include <iostream>
#include <map>
#include <string>

#include "cli/commands.h"
#include "cli/slam_flags.h"
#include "common/error.h"
#include "evaluator/evaluate.h"
#ifdef D3FLOW_EVALUATOR_SLAM_AVAILABLE
#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>

#include "common/progress.h"
#include "evaluator/dataset_source.h"
#include "evaluator/ply.h"
#include "evaluator/report.h"
#include "evaluator/slam_runner.h"
#ifdef D3FLOW_EVALUATOR_HAS_OPENCV
#include "evaluator/baseline_vo.h"
#include "evaluator/plot.h"
#endif
#endif

namespace d3flow {
namespace cli {
namespace {

// Everything `d3flow eval` accepts. Strings are parsed into the evaluator's enums in RunEval() so that a
// bad value is reported with the evaluator's message (exit code 2).
struct EvalCommandOptions {
  // Trajectory-file evaluation.
  eval::TrajectoryEvalOptions traj;
  std::string format;      // both files: tum | kitti | euroc (gt euroc csv, estimate tum) | tartanair; "" = detect
  std::string gt_format;   // overrides for one side
  std::string est_format;
  std::string align = "none";
  std::string association = "auto";
  double rpe_delta = 0.0;  // 0 = no RPE
  std::string rpe_unit = "frames";
  // Output.
  std::string output_format = "markdown";
  std::string save_aligned;  // optional: write the associated + aligned estimate (TUM)
  // Dataset mode (run the SLAM first).
  std::string dataset;       // folder | shard.h5 | synth:...
  std::string kind = "auto";
  std::string weights;
  bool droid_weights = false;
  uint64_t init_seed = 0;
  bool oracle = false, oracle_no_mask = false;
  std::string mode = "mono", preset, device = "cpu", out_dir, variant = "auto";
  int64_t height = 0, width = 0, max_frames = 0, stride = 1, max_keyframes = 0;
  int64_t filler_batch = 0;        // 0: SlamOptions' default
  int64_t filler_cache_mb = -1;    // < 0: SlamOptions' default
  int64_t edge_chunk = 0;          // SlamOptions::operator_edge_chunk (0: all edges at once)
  int64_t edge_pixels = 0;         // SlamOptions::operator_edge_pixels (0: off)
  SlamSpeedFlags speed;            // --amp, --fused-projection, ... --frontend-corr (cli/slam_flags.h)
  double filter_thresh = 0;
  int64_t filter_iters = 1;        // SlamOptions::filter_iters
  double filler_info_thresh = -1;  // < 0: SlamOptions' default
  double eta_mask = -1;            // < 0: the network's
  double keyframe_thresh = -1;     // < 0: the preset's / SlamOptions' default
  double motion_damping = -1;      // < 0: SlamOptions' default
  std::vector<int64_t> frontend_iters;  // empty: SlamOptions' default; {n1} or {n1, n2}
  bool no_baseline = false, baseline_only = false, quiet = false;
};

#ifdef D3FLOW_EVALUATOR_SLAM_AVAILABLE
std::atomic<bool> g_stop{false};

int RunDatasetEval(const EvalCommandOptions& o) {
  eval::SlamRunOptions r;
  r.slam.mode = slam::ParseMode(o.mode);
  if (!o.preset.empty()) slam::ApplyPreset(slam::ParsePreset(o.preset), &r.slam);
  if (o.filter_thresh > 0) {
    r.slam.filter_thresh = o.filter_thresh;
    r.weights_filter_thresh = false;
  }
  r.slam.filter_iters = o.filter_iters;
  if (o.max_keyframes > 0) r.slam.max_keyframes = o.max_keyframes;
  if (o.filler_batch > 0) r.slam.filler_batch = o.filler_batch;
  if (o.filler_cache_mb >= 0) r.slam.filler_cache_mb = o.filler_cache_mb;
  r.slam.operator_edge_chunk = o.edge_chunk;
  r.slam.operator_edge_pixels = o.edge_pixels;
  o.speed.CheckDevice("d3flow eval", o.device);
  o.speed.ApplyTo(&r.slam);
  if (o.filler_info_thresh >= 0) r.slam.filler_info_thresh = o.filler_info_thresh;
  if (o.keyframe_thresh >= 0) {
    r.slam.keyframe_thresh = o.keyframe_thresh;
    r.weights_keyframe_thresh = false;
  }
  if (o.motion_damping >= 0) {
    r.slam.motion_damping = o.motion_damping;
    r.weights_motion_damping = false;
  }
  if (!o.frontend_iters.empty()) {
    if (o.frontend_iters.size() > 2 || o.frontend_iters[0] < 1 || (o.frontend_iters.size() == 2 && o.frontend_iters[1] < 0))
      throw InvalidArgument("d3flow eval: --frontend-iters takes N1[,N2] with N1 >= 1 and N2 >= 0");
    r.slam.frontend_iters1 = o.frontend_iters[0];
    if (o.frontend_iters.size() == 2) r.slam.frontend_iters2 = o.frontend_iters[1];
  }
  r.eta_mask = o.eta_mask;
  r.slam.device = o.device;
  r.variant = o.variant;
  r.oracle = o.oracle;
  r.oracle_mask = !o.oracle_no_mask;
  r.weights = o.weights;
  r.droid_weights = o.droid_weights;
  r.init_seed = o.init_seed;
  r.height = o.height;
  r.width = o.width;
  r.max_frames = o.max_frames;
  r.stride = o.stride;
  const eval::ReportFormat fmt = eval::ParseReportFormat(o.output_format);
  if (o.baseline_only && o.no_baseline)
    throw InvalidArgument("d3flow eval: --baseline-only and --no-baseline exclude each other");
#ifndef D3FLOW_EVALUATOR_HAS_OPENCV
  if (o.baseline_only) throw InvalidArgument("d3flow eval: --baseline-only needs the OpenCV build (ORB VO)");
#endif
  if (!o.oracle && !o.baseline_only && o.weights.empty())
    std::fprintf(stderr, "d3flow eval: no --weights given: the network runs with random weights (the bundled "
                         "model: --weights models/d3flow_h200_run16a.pt, see models/README.md)\n");
  std::string detected;
  auto seqs = eval::OpenDataset(o.dataset, o.kind, &detected);
  // A TUM RGB-D or EuRoC folder gets DROID-SLAM's defaults for that dataset unless --preset says otherwise.
  std::string preset = o.preset;
  if (preset.empty() && (detected == "tum" || detected == "euroc")) {
    preset = detected;
    slam::ApplyPreset(slam::ParsePreset(preset), &r.slam);  // thresholds only: mode, device, buffer size stay
    if (o.filter_thresh > 0) r.slam.filter_thresh = o.filter_thresh;
    if (o.keyframe_thresh >= 0) r.slam.keyframe_thresh = o.keyframe_thresh;
    std::fprintf(stderr, "d3flow eval: %s folder: preset %s (DROID-SLAM's defaults for it; --preset overrides)\n",
                 detected.c_str(), preset.c_str());
  }
  std::signal(SIGINT, [](int) { g_stop = true; });
  std::vector<eval::ReportRow> rows;
  for (const auto& seq : seqs) {
    eval::SlamRunOptions rr = r;
    if (!preset.empty() && !o.height && !o.width)
      slam::PresetResolution(slam::ParsePreset(preset), seq.height, seq.width, &rr.height, &rr.width);
    eval::ReportRow row;
    row.sequence = seq.name;
    row.mode = o.mode;
    row.alignment = r.slam.mode == slam::Mode::kMono ? "sim3" : "se3";
    std::string dir;
    if (!o.out_dir.empty()) {
      dir = o.out_dir + "/" + seq.name;
      std::filesystem::create_directories(dir);
    }
    if (!o.baseline_only) {
      ProgressBar bar(seq.name, o.max_frames > 0 ? std::min<int64_t>(seq.num_frames, o.max_frames) : seq.num_frames,
                      !o.quiet);
      auto progress = [&](const slam::SlamProgress& p) {
        if (p.stage == "track") bar.Update(p.done, std::to_string(p.keyframes) + " kf");
      };
      eval::SequenceRun run = eval::RunSequence(seq, rr, progress, &g_stop);
      bar.Finish(std::to_string(run.result.stats.keyframes) + " kf");
      if (run.filter_thresh != rr.slam.filter_thresh && &seq == &seqs.front())
        std::fprintf(stderr, "d3flow eval: motion-filter threshold %g (stored with the weights; --filter-thresh "
                     "overrides it)\n", run.filter_thresh);
      row.method = run.method;
      row.frames = int64_t(run.estimate.size());
      row.keyframes = run.result.stats.keyframes;
      row.evaluated = run.evaluated;
      row.ate_rmse = run.ate_rmse;
      row.rpe_trans = run.rpe_trans;
      row.rpe_rot_deg = run.rpe_rot_deg;
      row.path_length = run.path_length;
      row.fps = run.fps;
      row.peak_memory_bytes = run.result.stats.peak_device_bytes;
      row.note = run.note;
      rows.push_back(row);
      if (!dir.empty()) {
        eval::WriteTumTrajectory(dir + "/traj_est.tum", run.estimate);
        if (!run.ground_truth.empty()) eval::WriteTumTrajectory(dir + "/traj_gt.tum", run.ground_truth);
        if (run.evaluated) eval::WriteTumTrajectory(dir + "/traj_est_aligned.tum", run.report.est_aligned);
        eval::WritePointCloudPly(dir + "/cloud.ply", run.result);
        eval::WriteMotionFilterCsv(dir + "/motion_filter.csv", run.result);
#ifdef D3FLOW_EVALUATOR_HAS_OPENCV
        // Units: the aligned estimate is in the ground truth's metres; an unaligned monocular one (and its
        // depths) in the SLAM's own scale.
        const bool metric_slam = r.slam.mode != slam::Mode::kMono;
        eval::PlotTrajectories(dir + "/trajectory.png", run.evaluated ? run.report.gt_associated : run.ground_truth,
                               run.evaluated ? run.report.est_aligned : run.estimate,
                               seq.name + " (" + run.method + ")", run.evaluated || metric_slam ? "m" : "SLAM unit");
        eval::WriteKeyframeVisuals(dir + "/keyframes", run.result, 8, metric_slam ? "m" : "SLAM unit");
#endif
      }
    }  // !baseline_only
#ifdef D3FLOW_EVALUATOR_HAS_OPENCV
    if (!o.no_baseline) {
      eval::BaselineVoOptions bo;
      bo.mode = r.slam.mode;
      std::vector<int64_t> ids;
      const int64_t n = o.max_frames > 0 ? std::min<int64_t>(seq.num_frames, o.max_frames * o.stride) : seq.num_frames;
      for (int64_t i = 0; i < n; i += o.stride) ids.push_back(i);
      auto vo = eval::RunBaselineVo(seq, bo, ids);
      eval::SequenceRun b;
      b.estimate = eval::TrajectoryFromPosesCw(vo.poses_cw, vo.timestamps);
      b.ground_truth = eval::GroundTruthTrajectory(seq, vo.frame_index);
      eval::EvaluateRun(&b, r.slam.mode, 1.0);
      eval::ReportRow vr = row;
      vr.method = "orb-vo (baseline)";
      vr.frames = int64_t(b.estimate.size());
      vr.keyframes = vo.keyframes;
      vr.evaluated = b.evaluated;
      vr.ate_rmse = b.ate_rmse;
      vr.rpe_trans = b.rpe_trans;
      vr.rpe_rot_deg = b.rpe_rot_deg;
      vr.path_length = b.path_length;
      vr.fps = vo.seconds > 0 ? vo.poses_cw.size() / vo.seconds : 0;
      vr.peak_memory_bytes = 0;
      vr.note = b.note.empty() ? std::to_string(vo.lost_frames) + " lost frames" : b.note;
      rows.push_back(vr);
      if (!dir.empty()) eval::WriteTumTrajectory(dir + "/traj_orb_vo.tum", b.estimate);
    }
#endif
  }
  const std::string table = eval::FormatRows(rows, fmt);
  std::cout << table;
  if (!o.out_dir.empty()) {
    const char* ext = fmt == eval::ReportFormat::kMarkdown ? "md" : fmt == eval::ReportFormat::kCsv ? "csv" : "json";
    std::ofstream(o.out_dir + "/report." + ext) << table;
  }
  return 0;
}
#endif

int RunEval(EvalCommandOptions o) {
  if (!o.dataset.empty()) {
    if (!o.traj.est_path.empty() || !o.traj.gt_path.empty())
      throw InvalidArgument("d3flow eval: give either a dataset or --traj/--gt, not both");
#ifdef D3FLOW_EVALUATOR_SLAM_AVAILABLE
    return RunDatasetEval(o);
#else
    throw InvalidArgument("d3flow eval <dataset>: this build has no SLAM (d3flow_evaluator_slam)");
#endif
  }
  eval::TrajectoryEvalOptions& t = o.traj;
  if (t.est_path.empty() || t.gt_path.empty()) {
    throw InvalidArgument("d3flow eval: give both --traj (estimate) and --gt (ground truth) files");
  }
  // Formats: --gt-format / --est-format win, then --format (evo's euroc mode: ground truth in EuRoC csv, estimate
  // in TUM), else each file's format is told by its content (eval::DetectTrajectoryFormat).
  auto format_of = [&](const std::string& side, const std::string& path, const std::string& from_format) {
    if (!from_format.empty()) return eval::ParseTrajectoryFormat(from_format);
    std::string why;
    const eval::TrajectoryFormat f = eval::DetectTrajectoryFormat(path, &why);
    std::fprintf(stderr, "d3flow eval: %s %s: %s format (%s; --%s-format overrides)\n", side.c_str(), path.c_str(),
                 eval::ToString(f).c_str(), why.c_str(), side == "ground truth" ? "gt" : "est");
    return f;
  };
  const std::string est_from_both = o.format == "euroc" ? "tum" : o.format;
  t.gt_format = format_of("ground truth", t.gt_path, o.gt_format.empty() ? o.format : o.gt_format);
  t.est_format = format_of("estimate", t.est_path, o.est_format.empty() ? est_from_both : o.est_format);
  t.alignment = eval::ParseAlignmentMethod(o.align);
  t.association.method = eval::ParseAssociationMethod(o.association);
  if (o.rpe_delta > 0.0) {
    t.compute_rpe = true;
    t.rpe.delta = o.rpe_delta;
    t.rpe.unit = eval::ParseDeltaUnit(o.rpe_unit);
  } else if (t.rpe.all_pairs) {
    throw InvalidArgument("d3flow eval: --all-pairs needs --rpe-delta");
  }
  const eval::ReportFormat out_format = eval::ParseReportFormat(o.output_format);

  const eval::EvalReport report = eval::EvaluateTrajectoryFiles(t);
  if (out_format == eval::ReportFormat::kMarkdown) {
    std::cout << "estimate: " << report.est_name << " (" << report.num_est << " poses), ground truth: "
              << report.gt_name << " (" << report.num_gt << " poses), " << report.association.size()
              << " associated (" << eval::ToString(report.association.method) << ")\n\n";
  }
  std::cout << eval::FormatReport(report, out_format);
  if (!o.save_aligned.empty()) {
    eval::WriteTrajectory(o.save_aligned, report.est_aligned, eval::TrajectoryFormat::kTum);
  }
  return 0;
}

Registrar reg{"eval", [](CLI::App& app, CommandFn* fn) {
                auto opts = std::make_shared<EvalCommandOptions>();
                auto* sub = app.add_subcommand(
                    "eval",
                    "Evaluate a trajectory against ground truth (APE/RPE as evo computes them), or run the SLAM on a "
                    "dataset and evaluate it: d3flow eval <folder | shard.h5 | synth:...> [--weights ckpt | --oracle]");
                auto& t = opts->traj;
                sub->add_option("dataset", opts->dataset,
                                "Dataset folder (TartanAir, PointOdyssey, TUM, EuRoC, KITTI, VKITTI2 layout), HDF5 "
                                "shard, or synth:k=v,...");
                sub->add_option("--traj", t.est_path, "Estimated trajectory file (files mode)");
                sub->add_option("--gt", t.gt_path, "Ground-truth trajectory file (files mode)");
                sub->add_option("--kind", opts->kind,
                                "Dataset kind: auto | tartanair | pointodyssey | tum | euroc | kitti | vkitti2 | "
                                "shard | synth")
                    ->capture_default_str();
                sub->add_option("--weights", opts->weights, "D3FlowNet checkpoint");
                sub->add_flag("--droid-weights", opts->droid_weights, "--weights is a DROID-SLAM state dict");
                sub->add_option("--init-seed", opts->init_seed,
                                "Seed of the network's initialisation (runs without --weights are reproducible)")
                    ->capture_default_str();
                sub->add_flag("--oracle", opts->oracle,
                              "Ground-truth correspondences (and GT dynamic masks) instead of the network");
                sub->add_flag("--oracle-no-mask", opts->oracle_no_mask, "Oracle without the GT dynamic masks");
                sub->add_option("--mode", opts->mode, "mono | stereo | rgbd")->capture_default_str();
                sub->add_option("--preset", opts->preset, "DROID defaults: demo | tum | euroc | tartanair | eth3d");
                sub->add_option("--device", opts->device, "cpu | cuda | cuda:N")->capture_default_str();
                sub->add_option("--variant", opts->variant,
                                "What --weights must be: auto (as the checkpoint says) | full | df | sf (sf = "
                                "static-flow-only weights); a mismatch is an error naming the file")
                    ->capture_default_str();
                sub->add_option("--height", opts->height, "Working height (multiple of 8; default: preset or image)");
                sub->add_option("--width", opts->width, "Working width (multiple of 8)");
                sub->add_option("--max-frames", opts->max_frames, "Use at most this many frames per sequence");
                sub->add_option("--stride", opts->stride, "Use every N-th frame")->capture_default_str();
                sub->add_option("--filter-thresh", opts->filter_thresh,
                                "Override the motion-filter threshold (default: the one stored with the weights, "
                                "else the preset's / DROID's 2.4)");
                sub->add_option("--filter-iters", opts->filter_iters,
                                "Update iterations of the motion filter's flow estimate (SlamOptions::filter_iters; "
                                "1 = DROID's one update from rest; more: the iterated flow, for networks whose first "
                                "update is short)")
                    ->check(CLI::PositiveNumber)
                    ->capture_default_str();
                sub->add_option("--keyframe-thresh", opts->keyframe_thresh,
                                "Keyframe t-2 is dropped when its frame distance (mean induced flow, px of the 1/8 "
                                "grid) to t-3 is below this (SlamOptions::keyframe_thresh; default: the one stored with "
                                "the weights, else the preset's / DROID's 4.0; 0 keeps every keyframe the motion filter "
                                "makes)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--motion-damping", opts->motion_damping,
                                "Initial pose of a new keyframe: 0 = the previous keyframe's (DROID), d in (0, 1] = "
                                "constant velocity damped by d (DPVO: 0.5) (SlamOptions::motion_damping; default: the one "
                                "stored with the weights, else 0)")
                    ->check(CLI::Range(0.0, 1.0));
                sub->add_option("--frontend-iters", opts->frontend_iters,
                                "N1[,N2]: frontend updates per new keyframe, then further ones when it is kept "
                                "(SlamOptions::frontend_iters1/2; DROID: 4,2)")
                    ->delimiter(',');
                sub->add_option("--max-keyframes", opts->max_keyframes, "Override the frame-buffer size");
                sub->add_option("--filler-batch", opts->filler_batch,
                                "Trajectory filler: non-keyframes refined together (SlamOptions::filler_batch, default "
                                "16; each pose is its own motion-only problem, but the update operator averages its "
                                "hidden state over the edges that share a keyframe, so the poses can move slightly)")
                    ->check(CLI::PositiveNumber);
                sub->add_option("--filler-cache-mb", opts->filler_cache_mb,
                                "Host memory for the non-keyframes' feature maps the filler reuses instead of re-reading "
                                "and re-encoding the frames (SlamOptions::filler_cache_mb, default 2048; 0 = off; the "
                                "poses are the same)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--edge-chunk", opts->edge_chunk,
                                "The update network over at most this many edges at a time (SlamOptions::"
                                "operator_edge_chunk: the same poses, a lower peak GPU memory; 0 = all at once)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--edge-pixels", opts->edge_pixels,
                                "The same by size: at most this many edges x (H/8) x (W/8) at a time (SlamOptions::"
                                "operator_edge_pixels, e.g. 76800: whole at 240x320, 25 edges at 240x808; 0 = off)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--amp", opts->speed.amp,
                                "Inference precision of the network (SlamOptions::amp): off (fp32, default) | fp16 "
                                "(CUDA only) | bf16 (CUDA; CPU for tests, slow). The encoders and the update network "
                                "run under autocast; correlation, DBA, poses, depths and the network's outputs stay "
                                "fp32 (docs/model.md)")
                    ->check(CLI::IsMember({"off", "fp16", "bf16"}));
                AddSlamSpeedFlags(
                    sub, &opts->speed,
                    {/*fused_projection=*/"Induced coordinates and frame distances on CUDA through the fused kernel "
                                          "(on, the default) or geo::ProjectiveTransform's ATen ops (off); same "
                                          "numbers to rounding; the CPU always takes the ATen path "
                                          "(SlamOptions::fused_projection)",
                     /*cuda_graphs=*/"The update network's per-edge pass through CUDA graphs captured per input "
                                     "shape and edge-count bucket of 16 (on) or eagerly (off, default); eager anyway "
                                     "under --amp fp16|bf16 and beyond 128 edges or 32 shapes; CUDA only "
                                     "(SlamOptions::cuda_graphs, docs/slam.md)",
                     /*ba_graphs=*/"The frontend's DBA steps (all steps of one bundle adjustment) through CUDA "
                                   "graphs captured per shape (on) or eagerly (off, default); eager anyway beyond "
                                   "256 edges or 64 shapes and after a capture failure; CUDA only "
                                   "(SlamOptions::ba_graphs, docs/slam.md)"});
                sub->add_option("--filler-info-thresh", opts->filler_info_thresh,
                                "Trajectory filler: keyframe pixels with less summed keyframe-edge weight than this "
                                "pull less (SlamOptions::filler_info_thresh, default 0.1; 0 = off)");
                sub->add_option("--eta-mask", opts->eta_mask,
                                "eta of the BA's mask weighting sigmoid(w - (1 - M_d) eta) (default: the network's, 10; "
                                "0 = the BA ignores the dynamic mask, a diagnostic)")
                    ->check(CLI::NonNegativeNumber);
                sub->add_option("--out", opts->out_dir,
                                "Write trajectories (TUM), plots, keyframe visualisations, cloud.ply, report here");
                sub->add_flag("--no-baseline", opts->no_baseline, "Skip the ORB VO baseline row");
                sub->add_flag("--baseline-only", opts->baseline_only,
                              "Only the ORB VO baseline row (no SLAM run; OpenCV builds)");
                sub->add_flag("--quiet", opts->quiet, "No progress bar");
                sub->add_option("--format", opts->format,
                                "File format of both: tum | kitti | euroc (gt EuRoC csv, estimate TUM) | tartanair "
                                "(default: told by each file's content)");
                sub->add_option("--gt-format", opts->gt_format, "The ground truth's format (wins over --format)");
                sub->add_option("--est-format", opts->est_format, "The estimate's format (wins over --format)");
                sub->add_option("--align", opts->align,
                                "Alignment: none | se3 | sim3 | tartanair | posyaw (rpg's 4-DoF yaw + translation)")
                    ->capture_default_str();
                sub->add_option("--association", opts->association,
                                "Pairing: auto (timestamps if both have them, else index) | evo | tum | index")
                    ->capture_default_str();
                sub->add_option("--max-diff", t.association.max_diff,
                                "Max timestamp difference for association (s)")
                    ->capture_default_str();
                sub->add_option("--t-offset", t.association.offset, "Time offset added to the estimate (s)")
                    ->capture_default_str();
                sub->add_option("--rpe-delta", opts->rpe_delta, "Also compute RPE over this delta (0 = off)");
                sub->add_option("--rpe-unit", opts->rpe_unit, "RPE delta unit: frames | m")->capture_default_str();
                sub->add_flag("--all-pairs", t.rpe.all_pairs, "RPE over all pairs instead of consecutive ones");
                sub->add_flag("--pairs-from-reference", t.rpe.pairs_from_reference,
                              "Choose RPE pairs on the ground truth instead of the estimate (evo's option)");
                sub->add_option("--output-format", opts->output_format, "Table format: markdown | csv | json")
                    ->capture_default_str();
                sub->add_option("--save-aligned", opts->save_aligned,
                                "Write the associated, aligned estimate here (TUM format)");
                sub->callback([fn, opts] { *fn = [opts] { return RunEval(*opts); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
