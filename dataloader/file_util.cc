// File helpers with errors that name the file and the reason.
#include "dataloader/file_util.h"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "common/error.h"

namespace d3flow {
namespace data {

namespace fs = std::filesystem;

std::vector<uint8_t> ReadFileBytes(const std::string& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw IoError(path, std::string("cannot open for reading: ") + std::strerror(errno));
  std::vector<uint8_t> out;
  uint8_t buf[1 << 16];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), f)) > 0) out.insert(out.end(), buf, buf + n);
  bool err = std::ferror(f);
  std::fclose(f);
  if (err) throw IoError(path, "read error");
  return out;
}

void WriteFileBytes(const std::string& path, const void* data, size_t size) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) throw IoError(path, std::string("cannot open for writing: ") + std::strerror(errno));
  size_t n = size ? std::fwrite(data, 1, size, f) : 0;
  bool ok = (n == size) && std::fclose(f) == 0;
  if (!ok) throw IoError(path, "write failed (disk full?)");
}

void WriteTextFile(const std::string& path, const std::string& text) { WriteFileBytes(path, text.data(), text.size()); }

std::vector<std::string> ReadLines(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw IoError(path, "cannot open for reading");
  std::vector<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == '\n')) line.pop_back();
    lines.push_back(line);
  }
  return lines;
}

void MakeDirs(const std::string& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) throw IoError(dir, "cannot create directory: " + ec.message());
}

bool IsDir(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}
bool IsFile(const std::string& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

std::string Fmt(const char* pattern, int i) {
  char buf[256];
  std::snprintf(buf, sizeof(buf), pattern, i);
  return buf;
}
std::string Fmt2(const char* pattern, int i, int j) {
  char buf[256];
  std::snprintf(buf, sizeof(buf), pattern, i, j);
  return buf;
}

}  // namespace data
}  // namespace d3flow
