// Minimal leveled logging to stderr with timestamps (thread-safe; no global macros beyond D3FLOW_LOG).
#pragma once

#include <sstream>
#include <string>

namespace d3flow {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };

void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();
void LogMessage(LogLevel level, const std::string& msg);

namespace internal {
class LogLine {
 public:
  explicit LogLine(LogLevel level) : level_(level) {}
  ~LogLine() { LogMessage(level_, stream_.str()); }
  std::ostringstream& stream() { return stream_; }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};
}  // namespace internal

}  // namespace d3flow

#define D3FLOW_LOG(level)                                                          \
  if (::d3flow::LogLevel::level < ::d3flow::GetLogLevel()) {                        \
  } else                                                                           \
    ::d3flow::internal::LogLine(::d3flow::LogLevel::level).stream()
