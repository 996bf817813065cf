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
