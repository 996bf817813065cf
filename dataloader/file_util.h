// Small file helpers whose errors name the file and the reason (d3flow::IoError).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace d3flow {
namespace data {

std::vector<uint8_t> ReadFileBytes(const std::string& path);
void WriteFileBytes(const std::string& path, const void* data, size_t size);
inline void WriteFileBytes(const std::string& path, const std::vector<uint8_t>& b) {
  WriteFileBytes(path, b.data(), b.size());
}
void WriteTextFile(const std::string& path, const std::string& text);
std::vector<std::string> ReadLines(const std::string& path);  // without trailing '\n' / '\r'
// Creates the directory and its parents; IoError when impossible (e.g. a parent is a file).
void MakeDirs(const std::string& dir);
bool IsDir(const std::string& path);
bool IsFile(const std::string& path);
// printf-style frame file name: Fmt("%06d_left.png", 3) -> "000003_left.png".
std::string Fmt(const char* pattern, int i);
std::string Fmt2(const char* pattern, int i, int j);

}  // namespace data
}  // namespace d3flow
