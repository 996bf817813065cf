// Terminal progress bar.
#include "common/progress.h"

#include <unistd.h>

#include <cstdio>

namespace d3flow {

ProgressBar::ProgressBar(std::string label, int64_t total, bool enabled)
    : label_(std::move(label)), total_(total), enabled_(enabled), tty_(isatty(fileno(stderr)) != 0),
      start_(std::chrono::steady_clock::now()), last_draw_(start_) {}

ProgressBar::~ProgressBar() {
  if (!finished_) Finish();
}

void ProgressBar::Update(int64_t done, const std::string& suffix) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ = done;
  Draw(suffix, false);
}

void ProgressBar::Increment(const std::string& suffix) {
  std::lock_guard<std::mutex> lock(mutex_);
  ++done_;
  Draw(suffix, false);
}

void ProgressBar::Finish(const std::string& suffix) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  Draw(suffix, true);
}

void ProgressBar::Draw(const std::string& suffix, bool final) {
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  double elapsed = std::chrono::duration<double>(now - start_).count();
  double frac = total_ > 0 ? static_cast<double>(done_) / static_cast<double>(total_) : 0.0;
  if (frac > 1.0) frac = 1.0;
  if (!final) {
    if (tty_) {
      if (now - last_draw_ < std::chrono::milliseconds(100)) return;
    } else {
      int decile = static_cast<int>(frac * 10);
      if (decile == last_decile_) return;
      last_decile_ = decile;
    }
  }
  last_draw_ = now;
  double rate = elapsed > 0 ? static_cast<double>(done_) / elapsed : 0.0;
  double eta = (rate > 0 && total_ > 0) ? static_cast<double>(total_ - done_) / rate : 0.0;
  constexpr int kWidth = 28;
  int filled = static_cast<int>(frac * kWidth);
  std::string bar(filled, '#');
  bar += std::string(kWidth - filled, '.');
  char line[512];
  if (total_ > 0) {
    std::snprintf(line, sizeof(line), "%s [%s] %lld/%lld %5.1f%% %.1f/s %.0fs eta %.0fs %s", label_.c_str(),
                  bar.c_str(), static_cast<long long>(done_), static_cast<long long>(total_), frac * 100.0, rate,
                  elapsed, eta, suffix.c_str());
  } else {
    std::snprintf(line, sizeof(line), "%s %lld %.1f/s %.0fs %s", label_.c_str(), static_cast<long long>(done_), rate,
                  elapsed, suffix.c_str());
  }
  if (tty_) {
    std::fprintf(stderr, "\r\033[K%s%s", line, final ? "\n" : "");
  } else {
    std::fprintf(stderr, "%s\n", line);
  }
  std::fflush(stderr);
}

}  // namespace d3flow
