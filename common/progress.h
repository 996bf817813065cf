// A terminal progress bar for long jobs (prepare, training, SLAM runs). Redraws in place on a TTY,
// prints a line every ~10% otherwise (logs, CI). Thread-safe Update().
#pragma once

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace d3flow {

class ProgressBar {
 public:
  // total: number of work items (0 = unknown). label: shown before the bar. enabled=false makes it silent.
  ProgressBar(std::string label, int64_t total, bool enabled = true);
  ~ProgressBar();
  void Update(int64_t done, const std::string& suffix = "");
  void Increment(const std::string& suffix = "");
  void Finish(const std::string& suffix = "");

 private:
  void Draw(const std::string& suffix, bool final);
  std::string label_;
  int64_t total_;
  int64_t done_ = 0;
  bool enabled_;
  bool tty_;
  bool finished_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
  std::mutex mutex_;
};

}  // namespace d3flow
