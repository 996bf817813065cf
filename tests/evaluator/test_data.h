// Where the evaluator tests find ../shared/data (override with $D3FLOW_SHARED_DATA) and scratch files.
#pragma once

#include <cstdlib>
#include <fstream>
#include <string>

#include <unistd.h>

namespace d3flow {
namespace eval {
namespace testing {

// CI clones the repository with shared/ as a sibling: <repo>/../shared/data.
inline std::string SharedDataDir() {
  if (const char* env = std::getenv("D3FLOW_SHARED_DATA")) return env;
  return std::string(D3FLOW_SOURCE_DIR) + "/../shared/data";
}

inline std::string TrajectoriesDir() { return SharedDataDir() + "/trajectories_evo"; }

inline bool FileExists(const std::string& path) { return std::ifstream(path).good(); }

// A file under the system temp dir with the given contents; returns its path.
inline std::string WriteTempFile(const std::string& name, const std::string& contents) {
  const char* tmp = std::getenv("TMPDIR");
  const std::string path = std::string(tmp ? tmp : "/tmp") + "/d3flow_eval_test_" + std::to_string(getpid()) + "_" + name;
  std::ofstream(path) << contents;
  return path;
}

}  // namespace testing
}  // namespace eval
}  // namespace d3flow
