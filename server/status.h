// Service status codes (the gRPC codes the service uses) and the exception that carries one; gRPC-free so the
// job manager and runners need not include grpc++. The gRPC layer maps them 1:1 (service.cc).
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace d3flow {
namespace server {

enum class Code {
  kOk,
  kCancelled,
  kInvalidArgument,
  kDeadlineExceeded,
  kNotFound,
  kFailedPrecondition,
  kOutOfRange,
  kResourceExhausted,
  kUnavailable,
  kUnauthenticated,
  kInternal,
};
// The gRPC name: "OK", "INVALID_ARGUMENT", ...
const char* CodeName(Code code);

class ServiceError : public std::runtime_error {
 public:
  ServiceError(Code code, const std::string& message) : std::runtime_error(message), code_(code) {}
  Code code() const { return code_; }

 private:
  Code code_;
};

// Throws ServiceError(kInvalidArgument, msg): request validation.
[[noreturn]] inline void Bad(const std::string& msg) { throw ServiceError(Code::kInvalidArgument, msg); }

// The error of a job that ran out of memory (RESOURCE_EXHAUSTED; the job fails, the server keeps serving): names
// the job, the device ("cpu", "cuda:0"), what the failed allocation asked for ("" = unknown), the allocator's
// message (first line, at most 400 characters) and what the user can change.
inline ServiceError OutOfMemoryError(const std::string& job_id, const std::string& device,
                                     const std::string& requested, const std::string& detail) {
  std::string d = detail.substr(0, detail.find('\n'));
  if (d.size() > 400) d = d.substr(0, 400) + "...";
  return ServiceError(Code::kResourceExhausted,
                      "job " + job_id + " ran out of memory on " + device +
                          (requested.empty() ? std::string() : " (asked for " + requested + ")") +
                          (d.empty() ? std::string() : ": " + d) +
                          ". The server keeps serving; to fit, run fewer jobs at once (d3flow serve --workers), a "
                          "smaller keyframe buffer (job option max_keyframes, default 512) or a lower working "
                          "resolution (job options height/width)");
}

// A value in an error message, doubles with full precision.
template <typename T>
std::string Str(const T& v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

}  // namespace server
}  // namespace d3flow
