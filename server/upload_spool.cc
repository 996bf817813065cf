// UploadSpool / ReplayUpload.
#include "server/upload_spool.h"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <vector>

#include "common/error.h"
#include "server/status.h"

namespace d3flow {
namespace server {
namespace {

constexpr char kMagic[] = "D3FLOWUP1\n";
constexpr size_t kMagicLen = sizeof(kMagic) - 1;

}  // namespace

UploadSpool::UploadSpool(std::string path) : path_(std::move(path)) {
  f_ = std::fopen(path_.c_str(), "wbx");
  if (!f_) Fail("cannot create the upload spool file", errno);
  if (std::fwrite(kMagic, 1, kMagicLen, f_) != kMagicLen) Fail("cannot write", errno);
  bytes_ = int64_t(kMagicLen);
}

UploadSpool::~UploadSpool() {
  if (f_) std::fclose(f_);
  if (!released_) ::unlink(path_.c_str());
}

void UploadSpool::Fail(const std::string& what, int err) {
  const Code code = (err == ENOSPC || err == EDQUOT || err == EFBIG) ? Code::kResourceExhausted : Code::kUnavailable;
  throw ServiceError(code, "job store: " + path_ + ": " + what + ": " + std::strerror(err));
}

void UploadSpool::Append(const v1::SubmitRequest& msg) {
  const std::string bytes = msg.SerializeAsString();
  const uint32_t n = uint32_t(bytes.size());
  const unsigned char len[4] = {uint8_t(n), uint8_t(n >> 8), uint8_t(n >> 16), uint8_t(n >> 24)};
  errno = 0;
  if (std::fwrite(len, 1, 4, f_) != 4 || std::fwrite(bytes.data(), 1, bytes.size(), f_) != bytes.size()) {
    Fail("cannot write the upload", errno ? errno : EIO);
  }
  bytes_ += 4 + int64_t(bytes.size());
}

void UploadSpool::Commit() {
  errno = 0;
  if (std::fflush(f_) != 0) Fail("cannot write the upload", errno ? errno : EIO);
  if (::fsync(::fileno(f_)) != 0) Fail("cannot fsync the upload", errno);
  const int rc = std::fclose(f_);
  f_ = nullptr;
  if (rc != 0) Fail("cannot close the upload", errno);
}

ParsedHeader ReplayUpload(const std::string& path, const ServerOptions& options) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw IoError(path, "cannot read the stored upload");
  char magic[kMagicLen];
  if (!f.read(magic, kMagicLen) || std::memcmp(magic, kMagic, kMagicLen) != 0) {
    throw IoError(path, "not an upload spool file (bad magic)");
  }
  auto next = [&](v1::SubmitRequest* msg) -> bool {
    unsigned char len[4];
    if (!f.read(reinterpret_cast<char*>(len), 4)) {
      if (f.gcount() == 0) return false;
      throw IoError(path, "truncated upload (record length)");
    }
    const uint32_t n = uint32_t(len[0]) | uint32_t(len[1]) << 8 | uint32_t(len[2]) << 16 | uint32_t(len[3]) << 24;
    std::string bytes(n, '\0');
    if (n > 0 && !f.read(&bytes[0], n)) throw IoError(path, "truncated upload (record body)");
    if (!msg->ParseFromString(bytes)) throw IoError(path, "unparsable upload record");
    return true;
  };
  v1::SubmitRequest msg;
  if (!next(&msg)) throw IoError(path, "empty upload (no header)");
  UploadAssembler upload(msg, options);
  while (next(&msg)) upload.Add(&msg);
  return upload.Finish();
}

}  // namespace server
}  // namespace d3flow
