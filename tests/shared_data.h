// The real data the tests read: ../shared/data beside the repository clone (CI clones the repository with shared/
// as a sibling), or $D3FLOW_SHARED_DATA. One place for where it is and what a test does without it.
//
//   TEST(Foo, ReadsKitti) {
//     D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo", "kitti00_first6");  // paths relative to the data folder
//     const std::string gt = d3flow::shared_data::Path("trajectories_evo/KITTI_00_gt.txt");
//     ...
//
// A missing path SKIPS the test (GTEST_SKIP) -- a clone elsewhere (a mktemp folder, a second worktree) has no
// ../shared/data -- except under CI (the environment variable CI is "true" or "1", as CI runners set it and .ci/run
// exports it): there the data folder must be present, so a missing path FAILS the test (GTEST_FAIL). Otherwise a
// CI machine without the data would report these tests as skipped, not failed, and they could silently never run.
//
// Namespace shared_data, not testing: a d3flow::testing would hide gtest's ::testing from the code of every
// d3flow namespace that says testing::... unqualified.
#pragma once

#include <gtest/gtest.h>

#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <initializer_list>
#include <string>

namespace d3flow {
namespace shared_data {

// $D3FLOW_SHARED_DATA when set, else <source dir>/../shared/data.
inline std::string Dir() {
  if (const char* env = std::getenv("D3FLOW_SHARED_DATA")) return env;
  return std::string(D3FLOW_SOURCE_DIR) + "/../shared/data";
}

// A path below Dir() ("trajectories_evo/KITTI_00_gt.txt").
inline std::string Path(const std::string& relative) { return Dir() + "/" + relative; }

// CI=true (or 1, any case): the data must be there, a missing path fails instead of skipping.
inline bool InCi() {
  const char* ci = std::getenv("CI");
  if (!ci) return false;
  std::string v(ci);
  for (char& c : v) c = char(std::tolower(static_cast<unsigned char>(c)));
  return v == "true" || v == "1";
}

// The first of the paths (relative to Dir()) that does not exist, as a full path; "" when all exist.
inline std::string FirstMissing(std::initializer_list<std::string> relative) {
  for (const std::string& r : relative) {
    std::error_code ec;
    if (!std::filesystem::exists(Path(r), ec)) return Path(r);
  }
  return "";
}

// Why the test stops: the missing path, the data folder and how to point elsewhere, and what CI=true changes.
inline std::string MissingMessage(const std::string& missing) {
  std::error_code ec;
  const std::string what = std::filesystem::exists(Dir(), ec)
                               ? missing + " not found in the shared data folder " + Dir()
                               : missing + " not found: the shared data folder " + Dir() + " does not exist";
  return what + " (../shared/data beside the repository clone; set D3FLOW_SHARED_DATA to point elsewhere)" +
         (InCi() ? "; CI=true: the data must be present in CI, so this fails instead of skipping"
                 : "; skipped (under CI=true this fails)");
}

}  // namespace shared_data
}  // namespace d3flow

// In a TEST body (it returns from the enclosing function, so not in a helper the test calls): skips the test when
// one of the paths (relative to the data folder) is missing, fails it instead under CI=true (see the top).
#define D3FLOW_REQUIRE_SHARED_DATA(...)                                                      \
  do {                                                                                       \
    const std::string d3flow_missing_ = ::d3flow::shared_data::FirstMissing({__VA_ARGS__});  \
    if (!d3flow_missing_.empty()) {                                                          \
      if (::d3flow::shared_data::InCi()) {                                                   \
        GTEST_FAIL() << ::d3flow::shared_data::MissingMessage(d3flow_missing_);              \
      } else {                                                                               \
        GTEST_SKIP() << ::d3flow::shared_data::MissingMessage(d3flow_missing_);              \
      }                                                                                      \
    }                                                                                        \
  } while (0)
