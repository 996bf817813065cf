// Trajectory-file evaluation (associate, align, APE, RPE) and report formatting (markdown / csv / json).
#include "evaluator/evaluate.h"

#include <cstdio>
#include <sstream>
#include <stdexcept>

#include "common/error.h"

namespace d3flow {
namespace eval {
namespace {

std::string Fixed(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6f", v);
  return buf;
}

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

std::string JsonNumber(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  return buf;
}

std::string RpeTitle(const std::string& what, const std::string& unit, const RpeOptions& o,
                     AlignmentMethod alignment) {
  std::ostringstream s;
  s << "RPE w.r.t. " << what << " (" << unit << ") for delta = ";
  if (o.unit == DeltaUnit::kFrames) {
    s << static_cast<long long>(o.delta);
  } else {
    // Python's float repr, as evo prints it: 10.0, 2.5
    std::ostringstream d;
    d << o.delta;
    s << d.str() << (d.str().find_first_of(".e") == std::string::npos ? ".0" : "");
  }
  s << " (" << ToString(o.unit) << ") using " << (o.all_pairs ? "all pairs" : "consecutive pairs") << " ("
    << AlignmentDescription(alignment) << ")";
  return s.str();
}

}  // namespace

void TrajectoryEvalOptions::Validate(bool need_paths) const {
  const char* kOwner = "TrajectoryEvalOptions";
  if (need_paths) {
    D3FLOW_CHECK_OPTION(!est_path.empty(), kOwner, "est_path", "\"\"");
    D3FLOW_CHECK_OPTION(!gt_path.empty(), kOwner, "gt_path", "\"\"");
  }
  D3FLOW_CHECK_OPTION(compute_ape || compute_rpe, kOwner, "compute_ape || compute_rpe", "false");
  association.Validate();
  if (compute_rpe) rpe.Validate();
}

const MetricResult& EvalReport::Get(const std::string& name) const {
  for (const auto& m : metrics)
    if (m.name == name) return m;
  throw std::out_of_range("EvalReport: no metric '" + name + "'");
}

EvalReport EvaluateTrajectories(const Trajectory& gt, const Trajectory& est, const TrajectoryEvalOptions& options) {
  options.Validate(false);
  EvalReport r;
  r.num_gt = gt.size();
  r.num_est = est.size();
  r.association = Associate(gt, est, options.association);
  r.gt_associated = gt.Subset(r.association.ref_ids);
  const Trajectory est_assoc = est.Subset(r.association.est_ids);
  r.alignment_method = options.alignment;
  r.alignment = ComputeAlignment(r.gt_associated, est_assoc, options.alignment);
  r.est_aligned = ApplyAlignment(est_assoc, r.alignment);
  const std::string how = AlignmentDescription(options.alignment);
  if (options.compute_ape) {
    MetricResult m;
    m.name = "ape_trans";
    m.unit = "m";
    m.title = "APE w.r.t. translation part (m) (" + how + ")";
    m.errors = ApeTranslationErrors(r.gt_associated, r.est_aligned);
    m.stats = ComputeStatistics(m.errors);
    r.metrics.push_back(std::move(m));
  }
  if (options.compute_rpe) {
    const IdPairs pairs =
        RpePairs(options.rpe.pairs_from_reference ? r.gt_associated.poses : r.est_aligned.poses, options.rpe);
    MetricResult t;
    t.name = "rpe_trans";
    t.unit = "m";
    t.title = RpeTitle("translation part", "m", options.rpe, options.alignment);
    t.errors = RpeErrors(r.gt_associated, r.est_aligned, pairs, RpeRelation::kTranslation);
    t.stats = ComputeStatistics(t.errors);
    r.metrics.push_back(std::move(t));
    MetricResult a;
    a.name = "rpe_rot";
    a.unit = "deg";
    a.title = RpeTitle("rotation angle in degrees", "deg", options.rpe, options.alignment);
    a.errors = RpeErrors(r.gt_associated, r.est_aligned, pairs, RpeRelation::kRotationAngleDeg);
    a.stats = ComputeStatistics(a.errors);
    r.metrics.push_back(std::move(a));
  }
  return r;
}

EstimateEvaluation EvaluateEstimate(const Trajectory& gt, const Trajectory& est, const TrajectoryEvalOptions& options) {
  EstimateEvaluation e;
  try {
    e.report = EvaluateTrajectories(gt, est, options);
    e.evaluated = true;
  } catch (const InvalidArgument& ex) {
    e.note = std::string("not evaluated: ") + ex.what();  // e.g. a degenerate (static) trajectory
  }
  return e;
}

TrajectoryEvalOptions SlamEvalOptions(slam::Mode mode, double rpe_delta) {
  TrajectoryEvalOptions o;
  o.alignment = mode == slam::Mode::kMono ? AlignmentMethod::kSim3 : AlignmentMethod::kSE3;
  o.association.method = AssociationMethod::kEvo;
  o.compute_rpe = true;
  o.rpe.delta = rpe_delta;
  return o;
}

EvalReport EvaluateTrajectoryFiles(const TrajectoryEvalOptions& options) {
  options.Validate(true);
  const Trajectory gt = ReadTrajectory(options.gt_path, options.gt_format);
  const Trajectory est = ReadTrajectory(options.est_path, options.est_format);
  EvalReport r = EvaluateTrajectories(gt, est, options);
  r.gt_name = options.gt_path;
  r.est_name = options.est_path;
  return r;
}

ReportFormat ParseReportFormat(const std::string& name) {
  if (name == "markdown" || name == "md") return ReportFormat::kMarkdown;
  if (name == "csv") return ReportFormat::kCsv;
  if (name == "json") return ReportFormat::kJson;
  throw InvalidArgument("unknown output format '" + name + "'; expected one of markdown, csv, json");
}

std::string FormatReport(const EvalReport& report, ReportFormat format) {
  std::ostringstream out;
  const std::string align = ToString(report.alignment_method);
  switch (format) {
    case ReportFormat::kMarkdown: {
      out << "| metric | unit | alignment | pairs | rmse | mean | median | std | min | max |\n"
          << "|---|---|---|---:|---:|---:|---:|---:|---:|---:|\n";
      for (const auto& m : report.metrics) {
        const auto& s = m.stats;
        out << "| " << m.name << " | " << m.unit << " | " << align << " | " << s.count << " | " << Fixed(s.rmse)
            << " | " << Fixed(s.mean) << " | " << Fixed(s.median) << " | " << Fixed(s.std) << " | "
            << Fixed(s.min) << " | " << Fixed(s.max) << " |\n";
      }
      if (report.alignment_method == AlignmentMethod::kSim3 ||
          report.alignment_method == AlignmentMethod::kTartanAir) {
        out << "\nscale correction: " << Fixed(report.alignment.s) << "\n";
      }
      break;
    }
    case ReportFormat::kCsv: {
      out << "metric,unit,alignment,pairs,rmse,mean,median,std,min,max\n";
      for (const auto& m : report.metrics) {
        const auto& s = m.stats;
        out << m.name << "," << m.unit << "," << align << "," << s.count << "," << Fixed(s.rmse) << ","
            << Fixed(s.mean) << "," << Fixed(s.median) << "," << Fixed(s.std) << "," << Fixed(s.min) << ","
            << Fixed(s.max) << "\n";
      }
      break;
    }
    case ReportFormat::kJson: {
      out << "{\n  \"gt\": " << JsonString(report.gt_name) << ",\n  \"est\": " << JsonString(report.est_name)
          << ",\n  \"poses_gt\": " << report.num_gt << ",\n  \"poses_est\": " << report.num_est
          << ",\n  \"association\": " << JsonString(ToString(report.association.method))
          << ",\n  \"matched\": " << report.association.size() << ",\n  \"alignment\": {\"method\": "
          << JsonString(align) << ", \"scale\": " << JsonNumber(report.alignment.s) << ", \"rotation\": [";
      for (int i = 0; i < 9; ++i) out << (i ? ", " : "") << JsonNumber(report.alignment.R(i / 3, i % 3));
      out << "], \"translation\": [" << JsonNumber(report.alignment.t.x()) << ", "
          << JsonNumber(report.alignment.t.y()) << ", " << JsonNumber(report.alignment.t.z())
          << "]},\n  \"metrics\": [";
      for (size_t k = 0; k < report.metrics.size(); ++k) {
        const auto& m = report.metrics[k];
        const auto& s = m.stats;
        out << (k ? "," : "") << "\n    {\"name\": " << JsonString(m.name) << ", \"title\": " << JsonString(m.title)
            << ", \"unit\": " << JsonString(m.unit) << ", \"pairs\": " << s.count
            << ", \"rmse\": " << JsonNumber(s.rmse) << ", \"mean\": " << JsonNumber(s.mean)
            << ", \"median\": " << JsonNumber(s.median) << ", \"std\": " << JsonNumber(s.std)
            << ", \"min\": " << JsonNumber(s.min) << ", \"max\": " << JsonNumber(s.max)
            << ", \"sse\": " << JsonNumber(s.sse) << "}";
      }
      out << "\n  ]\n}\n";
      break;
    }
  }
  return out.str();
}

}  // namespace eval
}  // namespace d3flow
