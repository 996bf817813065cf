// Evaluation of an estimated trajectory against ground truth (evo_ape / evo_rpe semantics) and its report.
//
// EvaluateTrajectories() is the file-free core (the SLAM runner calls it with in-memory trajectories);
// EvaluateTrajectoryFiles() reads both files first. Steps: associate (association.h) -> align the estimate
// to the reference (ape_rpe.h; the alignment is applied before APE and RPE, as evo_ape/evo_rpe -a do) ->
// APE (translation) -> optionally RPE (translation part and rotation angle in degrees).
#pragma once

#include <string>
#include <vector>

#include "core/geometry/align.h"
#include "core/slam/mode.h"
#include "evaluator/association.h"
#include "evaluator/ape_rpe.h"
#include "evaluator/trajectory.h"

namespace d3flow {
namespace eval {

struct TrajectoryEvalOptions {
  std::string est_path;  // estimate file (files mode only)
  std::string gt_path;   // reference file (files mode only)
  // Formats of the two files. evo's "euroc" mode means: gt in EuRoC csv, estimate in TUM.
  TrajectoryFormat est_format = TrajectoryFormat::kTum;
  TrajectoryFormat gt_format = TrajectoryFormat::kTum;
  AssociationOptions association;
  AlignmentMethod alignment = AlignmentMethod::kNone;
  bool compute_ape = true;
  bool compute_rpe = false;
  RpeOptions rpe;

  // Throws InvalidArgument "Invalid configuration. TrajectoryEvalOptions::<field> = ... Violated constraint: ...".
  // `need_paths`: the files mode requires est_path and gt_path.
  void Validate(bool need_paths) const;
};

struct MetricResult {
  std::string name;         // "ape_trans", "rpe_trans", "rpe_rot"
  std::string title;        // evo's title, e.g. "APE w.r.t. translation part (m) (not aligned)"
  std::string unit;         // "m" or "deg"
  ErrorStatistics stats;
  std::vector<double> errors;  // one per pair, in pair order
};

struct EvalReport {
  std::string est_name, gt_name;
  size_t num_est = 0, num_gt = 0;  // poses read
  Association association;
  AlignmentMethod alignment_method = AlignmentMethod::kNone;
  geo::Sim3Alignment alignment;  // estimate -> reference frame
  Trajectory est_aligned;        // associated + aligned estimate
  Trajectory gt_associated;      // associated reference
  std::vector<MetricResult> metrics;

  // The metric with this name; throws std::out_of_range when absent.
  const MetricResult& Get(const std::string& name) const;
};

// gt, est: trajectories as read (not yet associated). Throws InvalidArgument on bad options or data.
EvalReport EvaluateTrajectories(const Trajectory& gt, const Trajectory& est, const TrajectoryEvalOptions& options);
// Reads options.gt_path / options.est_path, then EvaluateTrajectories. Throws IoError / InvalidArgument.
EvalReport EvaluateTrajectoryFiles(const TrajectoryEvalOptions& options);

// An estimate's evaluation as `d3flow eval`, the service and `d3flow submit` report it: the report, or why there is
// none.
struct EstimateEvaluation {
  bool evaluated = false;
  EvalReport report;  // when evaluated
  std::string note;   // when not: "not evaluated: <why>" (bad options, too few poses, a degenerate trajectory)
};
// EvaluateTrajectories(gt, est, options) with its InvalidArgument turned into the note. gt, est: camera -> world.
EstimateEvaluation EvaluateEstimate(const Trajectory& gt, const Trajectory& est, const TrajectoryEvalOptions& options);
// How a SLAM run is evaluated: evo's association, Sim(3) alignment for monocular runs (their scale is the SLAM's)
// and SE(3) for stereo / RGB-D, APE and RPE over rpe_delta frames.
TrajectoryEvalOptions SlamEvalOptions(slam::Mode mode, double rpe_delta);

enum class ReportFormat { kMarkdown, kCsv, kJson };
ReportFormat ParseReportFormat(const std::string& name);  // markdown | csv | json
// A table with one row per metric: metric, alignment, pairs, rmse, mean, median, std, min, max (6 decimals).
std::string FormatReport(const EvalReport& report, ReportFormat format);

}  // namespace eval
}  // namespace d3flow
