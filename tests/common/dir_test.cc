// Tests of the POSIX directory helpers against a tree built here (and std::filesystem as the reference for what
// exists afterwards; this box's LibTorch does not carry the interposed iterator symbols, see common/dir.h).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "common/dir.h"
#include "common/error.h"

namespace d3flow {
namespace {

namespace fs = std::filesystem;

class Dir : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = (fs::temp_directory_path() / ("d3flow_dir_test_" + std::to_string(::getpid()))).string();
    fs::remove_all(root_);
    fs::create_directories(root_ + "/b/x/deep/deeper");
    fs::create_directories(root_ + "/a");
    fs::create_directories(root_ + "/c");
    std::ofstream(root_ + "/f.txt") << "1";
    std::ofstream(root_ + "/b/x/g.txt") << "2";
    std::ofstream(root_ + "/b/x/deep/deeper/h.txt") << "3";
    fs::create_directory_symlink(root_ + "/b", root_ + "/c/link_b");   // a link to a folder
    fs::create_directory_symlink(root_, root_ + "/b/x/loop");          // a cycle back to the root
  }
  void TearDown() override { fs::remove_all(root_); }
  std::string root_;
};

TEST_F(Dir, ListDirSortedWithTypes) {
  bool ok = false;
  const auto e = ListDir(root_, &ok);
  ASSERT_TRUE(ok);
  ASSERT_EQ(e.size(), 4u);
  EXPECT_EQ(e[0].name, "a");
  EXPECT_EQ(e[1].name, "b");
  EXPECT_EQ(e[2].name, "c");
  EXPECT_EQ(e[3].name, "f.txt");
  EXPECT_TRUE(e[0].is_dir);
  EXPECT_FALSE(e[0].is_file);
  EXPECT_TRUE(e[3].is_file);
  EXPECT_EQ(e[3].path, root_ + "/f.txt");
  const auto links = ListDir(root_ + "/c");
  ASSERT_EQ(links.size(), 1u);
  EXPECT_TRUE(links[0].is_dir);  // followed
  EXPECT_TRUE(ListDir(root_ + "/missing", &ok).empty());
  EXPECT_FALSE(ok);
  EXPECT_TRUE(ListDir(root_ + "/f.txt", &ok).empty());
  EXPECT_FALSE(ok);
}

TEST_F(Dir, WalkDirsDepthPruneAndCycle) {
  std::vector<std::pair<std::string, int>> seen;
  WalkDirs(root_, 10, [&](const std::string& p, int depth) {
    seen.emplace_back(p.substr(root_.size()), depth);
    return true;
  });
  // The link c/link_b is followed once; b/x/loop points at the root, which is on the path: not entered.
  const std::vector<std::pair<std::string, int>> want{
      {"/a", 1}, {"/b", 1}, {"/b/x", 2}, {"/b/x/deep", 3}, {"/b/x/deep/deeper", 4}, {"/c", 1}, {"/c/link_b", 2},
      {"/c/link_b/x", 3}, {"/c/link_b/x/deep", 4}, {"/c/link_b/x/deep/deeper", 5}};
  EXPECT_EQ(seen, want);

  seen.clear();
  WalkDirs(root_, 2, [&](const std::string& p, int depth) {
    seen.emplace_back(p.substr(root_.size()), depth);
    return p != root_ + "/c";  // prune c
  });
  const std::vector<std::pair<std::string, int>> want2{{"/a", 1}, {"/b", 1}, {"/b/x", 2}, {"/c", 1}};
  EXPECT_EQ(seen, want2);
}

TEST_F(Dir, RemoveAllRemovesTreeNotLinkTargets) {
  const std::string outside = root_ + "_outside";
  fs::create_directories(outside);
  std::ofstream(outside + "/keep.txt") << "k";
  fs::create_directory_symlink(outside, root_ + "/a/link_out");
  // Entries: a, a/link_out, b, b/x, b/x/g.txt, b/x/loop, b/x/deep, b/x/deep/deeper, h.txt, c, c/link_b, f.txt, root.
  EXPECT_EQ(RemoveAll(root_), 13u);
  EXPECT_FALSE(fs::exists(root_));
  EXPECT_TRUE(fs::exists(outside + "/keep.txt"));  // a link is removed, never followed
  EXPECT_EQ(RemoveAll(root_), 0u);                 // missing: nothing to do
  std::ofstream(outside + "/single") << "s";
  EXPECT_EQ(RemoveAll(outside + "/single"), 1u);
  fs::remove_all(outside);
}

}  // namespace
}  // namespace d3flow
