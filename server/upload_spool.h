// UploadSpool: the frames of a Submit stream written to disk as they arrive (the job store's uploads/), so a job
// that was queued or running when the server died can run again after a restart. Format: "D3FLOWUP1\n", then
// one record per stream message: 4-byte little-endian length + a serialized d3flow.v1.SubmitRequest (the header
// first). Commit() flushes and fsyncs; a spool that was never committed deletes its file. ReplayUpload reads a
// committed file back through UploadAssembler: the same validation as the live stream.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

#include "d3flow/v1/evaluation.pb.h"
#include "server/options.h"
#include "server/upload.h"

namespace d3flow {
namespace server {

class UploadSpool {
 public:
  // Throws ServiceError RESOURCE_EXHAUSTED / UNAVAILABLE naming the file when it cannot be created.
  explicit UploadSpool(std::string path);
  ~UploadSpool();  // deletes the file unless Release()d
  UploadSpool(const UploadSpool&) = delete;
  UploadSpool& operator=(const UploadSpool&) = delete;

  // Appends one stream message. Throws ServiceError (RESOURCE_EXHAUSTED on a full disk) naming the file.
  void Append(const v1::SubmitRequest& msg);
  // Flushes, fsyncs and closes the file.
  void Commit();
  const std::string& path() const { return path_; }
  int64_t bytes() const { return bytes_; }
  // The job store took the file over (renamed it): the destructor leaves it alone.
  void Release() { released_ = true; }

 private:
  [[noreturn]] void Fail(const std::string& what, int err);
  std::string path_;
  std::FILE* f_ = nullptr;
  int64_t bytes_ = 0;
  bool released_ = false;
};

// Reads a committed upload back into a job (as UploadAssembler::Finish). Throws IoError naming the file for a
// truncated or unreadable file, ServiceError when the upload no longer passes the server's limits.
ParsedHeader ReplayUpload(const std::string& path, const ServerOptions& options);

}  // namespace server
}  // namespace d3flow
