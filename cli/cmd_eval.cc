// `d3flow eval`: evaluate trajectories against ground truth (APE/RPE like evo_ape/evo_rpe) and print a table.
// d3flow-cli-requires: d3flow_evaluator
//
// Modes (one per invocation; the options struct below keeps one sub-struct per mode):
//   files:   --traj est.txt --gt gt.txt   evaluates trajectory files alone (evaluator/evaluate.h).
//   (later)  a dataset/checkpoint mode that runs the SLAM first and then evaluates its trajectory with the
//            same TrajectoryEvalOptions; add its fields to EvalCommandOptions and a branch in RunEval().
#include <CLI/CLI.hpp>

#include <cstdio>
#include <iostream>
#include <map>
#include <string>

#include "cli/commands.h"
#include "common/error.h"
#include "evaluator/evaluate.h"

namespace d3flow {
namespace cli {
namespace {

// Everything `d3flow eval` accepts. Strings are parsed into the evaluator's enums in RunEval() so that a
// bad value is reported with the evaluator's message (exit code 2).
struct EvalCommandOptions {
  // Trajectory-file evaluation.
  eval::TrajectoryEvalOptions traj;
  std::string format;      // both files: tum | kitti | euroc (gt euroc csv, estimate tum) | tartanair
  std::string gt_format;   // overrides for one side
  std::string est_format;
  std::string align = "none";
  std::string association = "auto";
  double rpe_delta = 0.0;  // 0 = no RPE
  std::string rpe_unit = "frames";
  // Output.
  std::string output_format = "markdown";
  std::string save_aligned;  // optional: write the associated + aligned estimate (TUM)
};

int RunEval(EvalCommandOptions o) {
  eval::TrajectoryEvalOptions& t = o.traj;
  if (t.est_path.empty() || t.gt_path.empty()) {
    throw InvalidArgument("d3flow eval: give both --traj (estimate) and --gt (ground truth) files");
  }
  const std::string both = o.format.empty() ? "tum" : o.format;
  t.gt_format = eval::ParseTrajectoryFormat(o.gt_format.empty() ? both : o.gt_format);
  // evo's euroc mode: ground truth in EuRoC csv, estimate in TUM.
  const std::string est_default = both == "euroc" ? "tum" : both;
  t.est_format = eval::ParseTrajectoryFormat(o.est_format.empty() ? est_default : o.est_format);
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
                    "eval", "Evaluate a trajectory against ground truth: APE and RPE as evo_ape/evo_rpe compute them");
                auto& t = opts->traj;
                sub->add_option("--traj", t.est_path, "Estimated trajectory file")->required();
                sub->add_option("--gt", t.gt_path, "Ground-truth trajectory file")->required();
                sub->add_option("--format", opts->format,
                                "File format: tum (default) | kitti | euroc (gt EuRoC csv, estimate TUM) | tartanair");
                sub->add_option("--gt-format", opts->gt_format, "Override the ground truth's format");
                sub->add_option("--est-format", opts->est_format, "Override the estimate's format");
                sub->add_option("--align", opts->align, "Alignment: none | se3 | sim3 | tartanair")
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
