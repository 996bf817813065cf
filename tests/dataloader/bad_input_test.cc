// Bad input through the real `d3flow` binary: each case exits != 0 with a message naming the file and the
// reason, and leaves no shard (nor temp file) behind.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>

#include "dataloader/file_util.h"
#include "dataloader/npy.h"
#include "dataloader/synth_io.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

namespace fs = std::filesystem;

struct Result {
  int code;
  std::string output;
};

Result RunCli(const std::string& args) {
  const std::string cmd = std::string(D3FLOW_BIN) + " " + args + " 2>&1";
  Result r{-1, ""};
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.output.append(buf, n);
  const int st = pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : 128;
  return r;
}

class BadInputTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::make_unique<testing::ScratchDir>("bad_input");
    SynthOptions o;
    o.width = 64;
    o.height = 48;
    o.num_frames = 5;
    o.stereo = false;
    WriteSynthDataset(SynthScene(o), dir_->path + "/pristine", {});
  }
  // A fresh copy of the dataset and an empty output folder for one case.
  std::string Case(const std::string& name) {
    const std::string c = dir_->path + "/" + name;
    fs::create_directories(c);
    fs::copy(dir_->path + "/pristine", c + "/data", fs::copy_options::recursive);
    fs::create_directories(c + "/out");
    return c;
  }
  static void ExpectFailure(const std::string& c, const std::string& extra, const std::vector<std::string>& needles) {
    const Result r = RunCli("prepare tartanair " + c + "/data --out " + c + "/out/shard.h5 --quiet --resize 64x48 " + extra);
    std::printf("exit %d: %s", r.code, r.output.c_str());
    EXPECT_NE(r.code, 0);
    for (const auto& n : needles) EXPECT_NE(r.output.find(n), std::string::npos) << "missing '" << n << "' in: " << r.output;
    if (fs::exists(c + "/out")) {
      EXPECT_TRUE(fs::is_empty(c + "/out")) << "partial shard or temp file left behind";
    }
  }
  std::unique_ptr<testing::ScratchDir> dir_;
};

TEST_F(BadInputTest, PristineDatasetWorks) {
  const std::string c = Case("ok");
  const Result r = RunCli("prepare tartanair " + c + "/data --out " + c + "/out/shard.h5 --quiet --flow-lo 0.5");
  EXPECT_EQ(r.code, 0) << r.output;
  const Result info = RunCli("shard info " + c + "/out/shard.h5");
  EXPECT_EQ(info.code, 0) << info.output;
  EXPECT_NE(info.output.find("5 frames"), std::string::npos) << info.output;
  std::printf("%s", info.output.c_str());
}

TEST_F(BadInputTest, MissingImage) {
  const std::string c = Case("missing");
  fs::remove(c + "/data/image_left/000002_left.png");
  ExpectFailure(c, "", {"000002_left.png", "missing"});
}

TEST_F(BadInputTest, CorruptImage) {
  const std::string c = Case("corrupt");
  WriteTextFile(c + "/data/image_left/000003_left.png", "this is not a png");
  ExpectFailure(c, "", {"000003_left.png", "cannot decode"});
}

TEST_F(BadInputTest, PoseFileWithWrongLineCount) {
  const std::string c = Case("poses");
  auto lines = ReadLines(c + "/data/pose_left.txt");
  lines.pop_back();
  std::string text;
  for (const auto& l : lines) text += l + "\n";
  WriteTextFile(c + "/data/pose_left.txt", text);
  ExpectFailure(c, "", {"pose_left.txt", "4 poses but 5 images"});
}

TEST_F(BadInputTest, DepthOfAnotherDtype) {
  const std::string c = Case("dtype");
  std::vector<double> d(64 * 48, 2.0);
  WriteNpy(c + "/data/depth_left/000001_left_depth.npy", MakeNpy<double>({48, 64}, d.data()));
  ExpectFailure(c, "", {"000001_left_depth.npy", "dtype <f8"});
}

TEST_F(BadInputTest, UnwritableOutput) {
  const std::string c = Case("unwritable");
  WriteTextFile(c + "/out/afile", "x");
  const Result r = RunCli("prepare tartanair " + c + "/data --out " + c + "/out/afile/shard.h5 --quiet");
  std::printf("exit %d: %s", r.code, r.output.c_str());
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.output.find("afile/shard.h5"), std::string::npos) << r.output;
  EXPECT_EQ(std::distance(fs::directory_iterator(c + "/out"), fs::directory_iterator()), 1);
}

TEST_F(BadInputTest, TruncatedShard) {
  const std::string c = Case("truncated");
  ASSERT_EQ(RunCli("prepare tartanair " + c + "/data --out " + c + "/out/shard.h5 --quiet").code, 0);
  const auto bytes = ReadFileBytes(c + "/out/shard.h5");
  WriteFileBytes(c + "/out/cut.h5", bytes.data(), bytes.size() * 2 / 3);
  const Result r = RunCli("shard info " + c + "/out/cut.h5");
  std::printf("exit %d: %s", r.code, r.output.c_str());
  EXPECT_NE(r.code, 0);
  EXPECT_NE(r.output.find("cut.h5"), std::string::npos);
  EXPECT_NE(r.output.find("truncated"), std::string::npos);
}

TEST_F(BadInputTest, BadOptionsNameTheField) {
  const std::string c = Case("options");
  const Result r = RunCli("prepare tartanair " + c + "/data --out " + c + "/out/shard.h5 --quiet --flow-lo 9 --flow-hi 3");
  EXPECT_EQ(r.code, 2) << r.output;
  EXPECT_NE(r.output.find("flow_hi"), std::string::npos) << r.output;
  const Result k = RunCli("prepare kitti " + c + "/data --out " + c + "/out/shard.h5 --quiet");
  EXPECT_NE(k.code, 0);
  EXPECT_NE(k.output.find("kitti"), std::string::npos) << k.output;
  EXPECT_TRUE(fs::is_empty(c + "/out"));
}

}  // namespace
}  // namespace data
}  // namespace d3flow
