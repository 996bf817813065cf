// Where the evaluator tests find ../shared/data (tests/shared_data.h: $D3FLOW_SHARED_DATA overrides; a test that
// reads it starts with D3FLOW_REQUIRE_SHARED_DATA) and scratch files.
#pragma once

#include <cstdlib>
#include <fstream>
#include <string>

#include <unistd.h>

#include "tests/shared_data.h"

namespace d3flow {
namespace eval {
namespace testing {

inline std::string SharedDataDir() { return shared_data::Dir(); }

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
