// `d3flow synth` + `d3flow submit` against a real server on 127.0.0.1: progress, ATE table, TUM trajectory, plot;
// the CLI's exit code and message for an UNAUTHENTICATED call.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "evaluator/trajectory.h"
#include "tests/server/test_util.h"
#include "tests/shared_data.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

int RunCommand(const std::string& cmd, std::string* output) {
  const std::string log = ::testing::TempDir() + "/d3flow_submit_cli_" + std::to_string(::getpid()) + ".log";
  const int rc = std::system((cmd + " > " + log + " 2>&1").c_str());
  std::ifstream f(log);
  std::stringstream s;
  s << f.rdbuf();
  *output = s.str();
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(SubmitCliTest, SynthSubmitPrintsAteAndWritesTrajectory) {
  const std::string dir = ::testing::TempDir() + "/d3flow_submit_" + std::to_string(::getpid());
  std::string out;
  ASSERT_EQ(RunCommand(std::string(D3FLOW_BIN) + " synth " + dir + "/seq --frames 10 --width 128 --height 96 "
                "--dynamic-objects 1 --quiet --threads 1", &out), 0) << out;
  ServerOptions o = LoopbackOptions();
  o.auth_token = "tok";
  TestServer ts(o);
  const std::string submit = std::string(D3FLOW_BIN) + " submit " + dir + "/seq --server " + ts.target() +
                             " --out " + dir + "/traj.txt --plot " + dir + "/plot.png --quiet";
  ASSERT_EQ(RunCommand(submit + " --token tok", &out), 0) << out;
  EXPECT_NE(out.find("ATE (RMSE) = "), std::string::npos) << out;
  EXPECT_NE(out.find("ape_trans"), std::string::npos) << out;
  // Issue 18 item 4: the speed seen through WatchJob (Progress.fps of the last report with frames processed).
  double fps = -1;
  int at = -1, of = -1;
  const size_t p = out.find("progress: last WatchJob Progress.fps ");
  ASSERT_NE(p, std::string::npos) << out;
  ASSERT_EQ(std::sscanf(out.c_str() + p, "progress: last WatchJob Progress.fps %lf at frame %d of %d", &fps, &at,
                        &of),
            3)
      << out;
  EXPECT_GT(fps, 0) << out;
  EXPECT_GE(at, 1) << out;
  EXPECT_LE(at, 10) << out;
  EXPECT_EQ(of, 10) << out;
  const eval::Trajectory t = eval::ReadTrajectory(dir + "/traj.txt", eval::TrajectoryFormat::kTum);
  EXPECT_EQ(t.size(), 10u);
  EXPECT_TRUE(std::ifstream(dir + "/plot.png").good());
  // The file holds the service's result.
  EvaluationClient client(ts.client_options("tok"));
  const auto jobs = client.List();
  ASSERT_EQ(jobs.size(), 1u);
  const ClientResult r = client.Result(jobs[0].id);
  ASSERT_EQ(r.trajectory.size(), t.size());
  for (size_t i = 0; i < t.size(); ++i) EXPECT_LT((r.trajectory.poses[i] - t.poses[i]).norm(), 1e-6);
  // Without the token: the CLI fails with the code in its message.
  EXPECT_NE(RunCommand(submit, &out), 0);
  EXPECT_NE(out.find("UNAUTHENTICATED"), std::string::npos) << out;
}

// Real-dataset layouts are found without --layout: the EuRoC sample of ../shared/data goes up as a stereo
// sequence; a folder of no known layout fails before any call, naming each layout it looked for.
TEST(SubmitCliTest, FindsRealLayoutsAndNamesWhatItTried) {
  const std::string dir = ::testing::TempDir() + "/d3flow_submit_layouts_" + std::to_string(::getpid());
  std::string out;
  ASSERT_EQ(RunCommand("mkdir -p " + dir + "/empty", &out), 0) << out;
  EXPECT_NE(RunCommand(std::string(D3FLOW_BIN) + " submit " + dir + "/empty --server 127.0.0.1:1 --quiet", &out), 0);
  for (const char* k : {"tartanair", "pointodyssey", "tum", "euroc", "kitti", "vkitti2"})
    EXPECT_NE(out.find(std::string("[") + k + ":"), std::string::npos) << k << " missing from: " << out;
  D3FLOW_REQUIRE_SHARED_DATA("euroc_v101_first12/mav0/cam0/data.csv");
  const std::string euroc = shared_data::Path("euroc_v101_first12");
  TestServer ts(LoopbackOptions());
  ASSERT_EQ(RunCommand(std::string(D3FLOW_BIN) + " submit " + euroc + " --mode stereo --frames 6 --server " +
                           ts.target() + " --out " + dir + "/euroc.txt --quiet", &out), 0) << out;
  EXPECT_NE(out.find("6 frames"), std::string::npos) << out;
  EXPECT_EQ(eval::ReadTrajectory(dir + "/euroc.txt", eval::TrajectoryFormat::kTum).size(), 6u);
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
