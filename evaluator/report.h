// Benchmark tables of SLAM runs: one row per (sequence, method) with ATE, RPE, fps, keyframes and peak memory,
// as markdown, CSV or JSON (the same ReportFormat as evaluate.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "evaluator/evaluate.h"

namespace d3flow {
namespace eval {

struct ReportRow {
  std::string sequence, method, mode, alignment;
  int64_t frames = 0, keyframes = 0;
  bool evaluated = false;
  double ate_rmse = 0;       // m (SE3) or GT units after Sim(3) alignment
  double rpe_trans = 0;      // m per rpe delta
  double rpe_rot_deg = 0;    // deg per rpe delta
  double path_length = 0;    // m of the GT path
  double fps = 0;            // frames / s of the whole run
  int64_t peak_memory_bytes = 0;
  std::string note;
};

// Columns: sequence, method, mode, align, frames, keyframes, ate_rmse, ate_%path, rpe_trans, rpe_rot_deg, fps,
// peak_mem_mb, note. Not-evaluated rows print "-" (markdown), empty (csv) or null (json).
std::string FormatRows(const std::vector<ReportRow>& rows, ReportFormat format);

}  // namespace eval
}  // namespace d3flow
