// POSIX directory helpers (see dir.h for why they exist).
#include "common/dir.h"

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "common/error.h"

namespace d3flow {
namespace {

void Walk(const std::string& dir, int depth, int max_depth, const std::function<bool(const std::string&, int)>& visit,
          std::vector<std::pair<dev_t, ino_t>>* stack) {
  for (const DirEntry& e : ListDir(dir)) {
    if (!e.is_dir) continue;
    struct stat st {};
    if (::stat(e.path.c_str(), &st) != 0) continue;
    const auto id = std::make_pair(st.st_dev, st.st_ino);
    if (std::find(stack->begin(), stack->end(), id) != stack->end()) continue;  // a link cycle
    if (!visit(e.path, depth) || depth >= max_depth) continue;
    stack->push_back(id);
    Walk(e.path, depth + 1, max_depth, visit, stack);
    stack->pop_back();
  }
}

}  // namespace

std::vector<DirEntry> ListDir(const std::string& dir, bool* ok) {
  std::vector<DirEntry> out;
  DIR* d = ::opendir(dir.c_str());
  if (ok) *ok = d != nullptr;
  if (!d) return out;
  while (const dirent* e = ::readdir(d)) {
    const std::string name = e->d_name;
    if (name == "." || name == "..") continue;
    DirEntry de;
    de.name = name;
    de.path = dir.empty() || dir.back() == '/' ? dir + name : dir + "/" + name;
    struct stat st {};
    if (::stat(de.path.c_str(), &st) == 0) {
      de.is_dir = S_ISDIR(st.st_mode);
      de.is_file = S_ISREG(st.st_mode);
    }
    out.push_back(std::move(de));
  }
  ::closedir(d);
  std::sort(out.begin(), out.end(), [](const DirEntry& a, const DirEntry& b) { return a.name < b.name; });
  return out;
}

void WalkDirs(const std::string& root, int max_depth, const std::function<bool(const std::string&, int)>& visit) {
  if (max_depth < 1) return;
  std::vector<std::pair<dev_t, ino_t>> stack;
  struct stat st {};
  if (::stat(root.c_str(), &st) == 0) stack.emplace_back(st.st_dev, st.st_ino);
  Walk(root, 1, max_depth, visit, &stack);
}

size_t RemoveAll(const std::string& path) {
  struct stat st {};
  if (::lstat(path.c_str(), &st) != 0) {
    if (errno == ENOENT) return 0;
    throw IoError(path, std::string("cannot remove: ") + std::strerror(errno));
  }
  size_t n = 0;
  if (S_ISDIR(st.st_mode)) {
    DIR* d = ::opendir(path.c_str());
    if (!d) throw IoError(path, std::string("cannot list for removal: ") + std::strerror(errno));
    std::vector<std::string> names;
    while (const dirent* e = ::readdir(d)) {
      const std::string name = e->d_name;
      if (name != "." && name != "..") names.push_back(name);
    }
    ::closedir(d);
    for (const auto& name : names) n += RemoveAll(path + "/" + name);
    if (::rmdir(path.c_str()) != 0) throw IoError(path, std::string("cannot remove: ") + std::strerror(errno));
  } else if (::unlink(path.c_str()) != 0) {
    throw IoError(path, std::string("cannot remove: ") + std::strerror(errno));
  }
  return n + 1;
}

}  // namespace d3flow
