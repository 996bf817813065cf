// Directory listing, walking and removal on POSIX calls instead of std::filesystem's iterators.
//
// Why: PyTorch's LibTorch wheels (2.5 and later, pytorch/pytorch#133437) export a statically linked copy of
// libstdc++'s std::filesystem iterator symbols from libtorch_cpu.so. In a program linked against them, calls to
// recursive_directory_iterator (and remove_all, which uses it inside libstdc++) can bind to that copy and crash
// on the mismatched internals -- seen as a SIGSEGV with an unwindable stack on the GPU machine (PyTorch 2.11).
// Every directory walk of the project goes through here; std::filesystem's path arithmetic stays in use.
#pragma once

#include <functional>
#include <string>
#include <vector>

namespace d3flow {

struct DirEntry {
  std::string name;  // file name only
  std::string path;  // dir + "/" + name
  bool is_dir = false, is_file = false;  // after following symbolic links (stat)
};

// Entries of `dir` without "." and "..", sorted by name. Empty when `dir` is not a readable directory (*ok false).
std::vector<DirEntry> ListDir(const std::string& dir, bool* ok = nullptr);

// Visits the directories below `root` (not root itself) depth-first in name order with their depth (1 = a child of
// root), down to max_depth; `visit` returns whether to descend into that directory. Symbolic links to directories
// are followed (as the dataset layouts use them), a directory already on the current path is not re-entered.
void WalkDirs(const std::string& root, int max_depth, const std::function<bool(const std::string&, int)>& visit);

// Removes `path` and everything below it (symbolic links are removed, not followed). Returns the number of
// entries removed; a missing path removes nothing. Throws d3flow::IoError naming the entry that could not go.
size_t RemoveAll(const std::string& path);

}  // namespace d3flow
