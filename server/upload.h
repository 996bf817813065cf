// Upload assembly and validation of a Submit stream (header, then frames), gRPC-free: the service feeds it the
// messages it reads, the fuzz target (tests/server/fuzz_submit.cc) feeds it messages parsed from raw bytes.
// Every check throws ServiceError with the code the service answers (INVALID_ARGUMENT naming the field or frame,
// FAILED_PRECONDITION, OUT_OF_RANGE); image sizes are read from the PNG/JPEG header and checked against the limits
// before anything is decoded.
#pragma once

#include <deque>
#include <future>
#include <memory>
#include <string>

#include "d3flow/v1/evaluation.pb.h"
#include "server/job_runner.h"
#include "server/options.h"

namespace d3flow {
namespace server {

struct ParsedHeader {
  JobSpec spec;  // sequence without frames yet (name, intrinsics, timestamps, GT), mode, options, eval
  std::string idempotency_key;
  double deadline_s = 0;  // run-time limit (> 0): the header's, else the server default
  double depth_scale = 1000;
};

// Validates a header against the server limits. Throws ServiceError (INVALID_ARGUMENT naming the field,
// OUT_OF_RANGE for header.num_frames above the limit).
ParsedHeader ParseHeader(const v1::SubmitHeader& header, const ServerOptions& options);

class UploadAssembler {
 public:
  // `first`: the stream's first message; FAILED_PRECONDITION when it is a frame, else as ParseHeader.
  UploadAssembler(const v1::SubmitRequest& first, const ServerOptions& options);
  ~UploadAssembler();
  UploadAssembler(const UploadAssembler&) = delete;
  UploadAssembler& operator=(const UploadAssembler&) = delete;
  const ParsedHeader& header() const { return header_; }
  int frames_received() const;

  // One more message: a frame (its image bytes are moved out of *msg) or a misplaced header
  // (FAILED_PRECONDITION). Frame checks: index order, count (OUT_OF_RANGE beyond num_frames), size within the
  // limits (OUT_OF_RANGE) and equal to frame 0's, right / depth present and matching per mode -- at once; that the
  // left / right images decode to that size -- on worker threads, at most 8 frames behind: a failure is thrown by
  // a later Add or by Finish, always the earliest failing frame's.
  void Add(v1::SubmitRequest* msg);
  // End of stream: the frame count must equal header.num_frames. Returns the job (frames decoded lazily by the
  // sequence's loaders, which own the encoded bytes). The assembler is empty afterwards.
  ParsedHeader Finish();

 private:
  struct Frames;
  void AddChecked(v1::SubmitRequest* msg);
  static size_t DecodeCheckWindow();
  void WaitDecodeChecks(size_t keep);  // until at most `keep` are pending; rethrows the first failure
  std::deque<std::future<void>> decode_checks_;
  const ServerOptions options_;
  ParsedHeader header_;
  std::shared_ptr<Frames> frames_;
  int width_ = 0, height_ = 0;
};

}  // namespace server
}  // namespace d3flow
