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

// Shard v2 through the CLI: `synth --preset diverse` + `prepare --image-codec jpeg` + `shard info` naming the codec;
// bad codec / quality / preset values exit 2 naming the option.
TEST_F(BadInputTest, JpegShardThroughTheCli) {
  const std::string c = Case("jpeg");
  const Result s = RunCli("synth " + c + "/div --preset diverse --sequences 2 --seed 7 --frames 6 --width 64 "
                          "--height 48 --mono --layout tartanair --quiet --verbose");
  EXPECT_EQ(s.code, 0) << s.output;
  EXPECT_NE(s.output.find("preset diverse"), std::string::npos) << s.output;
  EXPECT_NE(s.output.find("seq_001: seed 8 scene="), std::string::npos) << s.output;
  const Result r = RunCli("prepare tartanair " + c + "/div --out " + c + "/out/v2.h5 --quiet --no-gt --flow-lo 0.5 "
                          "--image-codec jpeg --jpeg-quality 85");
  EXPECT_EQ(r.code, 0) << r.output;
  const Result info = RunCli("shard info " + c + "/out/v2.h5");
  EXPECT_EQ(info.code, 0) << info.output;
  std::printf("%s", info.output.c_str());
  EXPECT_NE(info.output.find("version 2"), std::string::npos) << info.output;
  EXPECT_NE(info.output.find("image codec jpeg"), std::string::npos) << info.output;
  EXPECT_NE(info.output.find("gt=no"), std::string::npos) << info.output;
  const Result bad = RunCli("prepare tartanair " + c + "/data --out " + c + "/out/x.h5 --quiet --image-codec png");
  EXPECT_EQ(bad.code, 2) << bad.output;
  EXPECT_NE(bad.output.find("image_codec"), std::string::npos) << bad.output;
  const Result badq = RunCli("prepare tartanair " + c + "/data --out " + c + "/out/x.h5 --quiet --image-codec jpeg "
                             "--jpeg-quality 0");
  EXPECT_EQ(badq.code, 2) << badq.output;
  EXPECT_NE(badq.output.find("jpeg_quality"), std::string::npos) << badq.output;
  EXPECT_FALSE(fs::exists(c + "/out/x.h5"));
  const Result badp = RunCli("synth " + c + "/y --preset wild --quiet");
  EXPECT_EQ(badp.code, 2) << badp.output;
  EXPECT_NE(badp.output.find("--preset"), std::string::npos) << badp.output;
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
