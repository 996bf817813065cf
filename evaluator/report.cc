// FormatRows: markdown / CSV / JSON benchmark tables.
#include "evaluator/report.h"

#include <cstdio>
#include <sstream>

namespace d3flow {
namespace eval {

namespace {
std::string F(double v, int prec) {
  char b[64];
  std::snprintf(b, sizeof(b), "%.*f", prec, v);
  return b;
}
std::string JsonStr(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) {
      o += ' ';
      continue;
    }
    o += c;
  }
  return o + "\"";
}
std::string CsvStr(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string o = "\"";
  for (char c : s) o += c == '"' ? std::string("\"\"") : std::string(1, c);
  return o + "\"";
}
}  // namespace

std::string FormatRows(const std::vector<ReportRow>& rows, ReportFormat format) {
  std::ostringstream s;
  const char* cols[] = {"sequence", "method", "mode", "align", "frames", "keyframes", "ate_rmse", "ate_pct_path",
                        "rpe_trans", "rpe_rot_deg", "fps", "peak_mem_mb", "note"};
  auto pct = [](const ReportRow& r) { return r.path_length > 0 ? 100.0 * r.ate_rmse / r.path_length : 0.0; };
  if (format == ReportFormat::kMarkdown) {
    s << "|";
    for (auto c : cols) s << " " << c << " |";
    s << "\n|";
    for (size_t k = 0; k < sizeof(cols) / sizeof(cols[0]); ++k) s << "---|";
    s << "\n";
    for (const auto& r : rows) {
      auto m = [&](double v, int p) { return r.evaluated ? F(v, p) : std::string("-"); };
      s << "| " << r.sequence << " | " << r.method << " | " << r.mode << " | " << r.alignment << " | " << r.frames
        << " | " << r.keyframes << " | " << m(r.ate_rmse, 4) << " | " << m(pct(r), 2) << " | " << m(r.rpe_trans, 4)
        << " | " << m(r.rpe_rot_deg, 3) << " | " << F(r.fps, 1) << " | " << F(r.peak_memory_bytes / 1048576.0, 1)
        << " | " << r.note << " |\n";
    }
  } else if (format == ReportFormat::kCsv) {
    for (size_t k = 0; k < sizeof(cols) / sizeof(cols[0]); ++k) s << (k ? "," : "") << cols[k];
    s << "\n";
    for (const auto& r : rows) {
      auto m = [&](double v, int p) { return r.evaluated ? F(v, p) : std::string(); };
      s << CsvStr(r.sequence) << "," << CsvStr(r.method) << "," << r.mode << "," << r.alignment << "," << r.frames
        << "," << r.keyframes << "," << m(r.ate_rmse, 6) << "," << m(pct(r), 4) << "," << m(r.rpe_trans, 6) << ","
        << m(r.rpe_rot_deg, 6) << "," << F(r.fps, 3) << "," << F(r.peak_memory_bytes / 1048576.0, 3) << ","
        << CsvStr(r.note) << "\n";
    }
  } else {
    s << "[";
    for (size_t k = 0; k < rows.size(); ++k) {
      const auto& r = rows[k];
      auto m = [&](double v, int p) { return r.evaluated ? F(v, p) : std::string("null"); };
      s << (k ? ",\n " : "\n ") << "{\"sequence\": " << JsonStr(r.sequence) << ", \"method\": " << JsonStr(r.method)
        << ", \"mode\": " << JsonStr(r.mode) << ", \"align\": " << JsonStr(r.alignment) << ", \"frames\": " << r.frames
        << ", \"keyframes\": " << r.keyframes << ", \"ate_rmse\": " << m(r.ate_rmse, 6)
        << ", \"ate_pct_path\": " << m(pct(r), 4) << ", \"rpe_trans\": " << m(r.rpe_trans, 6)
        << ", \"rpe_rot_deg\": " << m(r.rpe_rot_deg, 6) << ", \"fps\": " << F(r.fps, 3)
        << ", \"peak_mem_bytes\": " << r.peak_memory_bytes << ", \"note\": " << JsonStr(r.note) << "}";
    }
    s << "\n]\n";
  }
  return s.str();
}

}  // namespace eval
}  // namespace d3flow
