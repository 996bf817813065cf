// `d3flow eval --traj/--gt` and `d3flow plot-loss` as a user runs them: formats told by content and checked against
// evo's published numbers (REFERENCE_VALUES.txt), --format / --gt-format winning, posyaw through the CLI, and the
// loss figure's PNG (its size read from the file's IHDR chunk).
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "tests/evaluator/test_data.h"

namespace d3flow {
namespace eval {
namespace {

using testing::TrajectoriesDir;
using testing::WriteTempFile;

int RunCmd(const std::string& cmd, std::string* out) {
  out->clear();
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return -1;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) out->append(buf, n);
  const int st = pclose(p);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

const std::string kBin = D3FLOW_BIN;

TEST(EvalCli, DetectsKittiAndTumByContentAndMatchesEvo) {
  D3FLOW_REQUIRE_SHARED_DATA("trajectories_evo");
  const std::string dir = TrajectoriesDir();
  std::string out;
  // evo_ape kitti KITTI_00_gt.txt KITTI_00_ORB.txt -a -s: rmse=0.937709 (REFERENCE_VALUES.txt) -- no --format given.
  ASSERT_EQ(RunCmd(kBin + " eval --traj " + dir + "/KITTI_00_ORB.txt --gt " + dir + "/KITTI_00_gt.txt --align sim3", &out),
            0)
      << out;
  EXPECT_NE(out.find("kitti format (12 numbers per line"), std::string::npos) << out;
  EXPECT_NE(out.find("| ape_trans | m | sim3 | 4541 | 0.937709 | 0.872693 | 0.844691 | 0.343083 | 0.179515 | 2.693500 |"),
            std::string::npos)
      << out;
  // evo_ape tum fr2_desk_groundtruth.txt fr2_desk_ORB.txt -a: rmse=0.008119.
  ASSERT_EQ(RunCmd(kBin + " eval --traj " + dir + "/fr2_desk_ORB.txt --gt " + dir + "/fr2_desk_groundtruth.txt --align se3",
                &out),
            0)
      << out;
  EXPECT_NE(out.find("| ape_trans | m | se3 | 2174 | 0.008119 |"), std::string::npos) << out;
  EXPECT_NE(out.find("tum format"), std::string::npos) << out;
  // An explicit format wins over the content: KITTI files read as TUM fail, naming the file and line.
  EXPECT_EQ(RunCmd(kBin + " eval --traj " + dir + "/KITTI_00_ORB.txt --gt " + dir + "/KITTI_00_gt.txt --format tum", &out),
            2)
      << out;
  EXPECT_NE(out.find("KITTI_00_gt.txt:1: 12 values, expected 8"), std::string::npos) << out;
  EXPECT_EQ(RunCmd(kBin + " eval --traj " + dir + "/fr2_desk_ORB.txt --gt " + dir +
                    "/fr2_desk_groundtruth.txt --gt-format kitti",
                &out),
            2)
      << out;
  EXPECT_NE(out.find("fr2_desk_groundtruth.txt:4: 8 values, expected 12"), std::string::npos) << out;
}

TEST(EvalCli, EurocCsvGroundTruthAndPosYaw) {
  D3FLOW_REQUIRE_SHARED_DATA("euroc_v101_first12/groundtruth_body_tum.txt");
  // The EuRoC sample's body poses as a state_groundtruth_estimate0/data.csv (w first, ns) against the same poses
  // in TUM, yawed by 90 degrees about z and shifted: posyaw (and SE(3)) undo it; without alignment the APE is the
  // offset.
  const std::string tum = testing::SharedDataDir() + "/euroc_v101_first12/groundtruth_body_tum.txt";
  std::ifstream in(tum);
  std::string csv = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n";
  std::string est;
  int n = 0;
  for (std::string line; std::getline(in, line);) {
    if (line.empty() || line[0] == '#') continue;
    ++n;
    std::istringstream f(line);
    std::string t;
    double x, y, z, qx, qy, qz, qw;
    f >> t >> x >> y >> z >> qx >> qy >> qz >> qw;
    const std::string ns = t.substr(0, t.find('.')) + (t.substr(t.find('.') + 1) + "000000000").substr(0, 9);
    char b[512];
    std::snprintf(b, sizeof(b), "%s,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f\n", ns.c_str(), x, y, z, qw, qx, qy, qz);
    csv += b;
    // Rz(90 deg): (x, y) -> (-y, x); q' = q_z(90) * q, then + (10, 20, 0).
    const double c = std::sqrt(0.5);
    const double rw = c * qw - c * qz, rx = c * qx - c * qy, ry = c * qy + c * qx, rz = c * qz + c * qw;
    std::snprintf(b, sizeof(b), "%s %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n", t.c_str(), -y + 10, x + 20, z, rx, ry, rz,
                  rw);
    est += b;
  }
  const std::string gt_path = WriteTempFile("gt_euroc.csv", csv), est_path = WriteTempFile("est_yawed.tum", est);
  std::string out;
  ASSERT_EQ(RunCmd(kBin + " eval --traj " + est_path + " --gt " + gt_path + " --align posyaw --output-format csv", &out), 0)
      << out;
  EXPECT_NE(out.find("euroc format (comma-separated, nanosecond timestamps"), std::string::npos) << out;
  ASSERT_GE(n, 10);
  const std::string posyaw = "ape_trans,m,posyaw," + std::to_string(n) + ",";  // every pose associated
  const size_t row = out.find(posyaw);
  ASSERT_NE(row, std::string::npos) << out;
  const double rmse = std::stod(out.substr(row + posyaw.size()));
  EXPECT_LT(rmse, 1e-6) << out;
  ASSERT_EQ(RunCmd(kBin + " eval --traj " + est_path + " --gt " + gt_path + " --output-format csv", &out), 0) << out;
  const std::string none = "ape_trans,m,none," + std::to_string(n) + ",";
  const size_t raw = out.find(none);
  ASSERT_NE(raw, std::string::npos) << out;
  EXPECT_GT(std::stod(out.substr(raw + none.size())), 10.0) << out;
  EXPECT_EQ(RunCmd(kBin + " eval --traj " + est_path + " --gt " + gt_path + " --align yaw", &out), 2) << out;
  EXPECT_NE(out.find("posyaw"), std::string::npos) << out;  // the message lists the choices
}

// Width and height of a PNG from its IHDR chunk.
bool PngSize(const std::string& path, uint32_t* w, uint32_t* h) {
  std::ifstream f(path, std::ios::binary);
  unsigned char b[24];
  if (!f.read(reinterpret_cast<char*>(b), 24)) return false;
  if (b[0] != 0x89 || b[1] != 'P' || b[12] != 'I' || b[15] != 'R') return false;
  *w = (uint32_t(b[16]) << 24) | (uint32_t(b[17]) << 16) | (uint32_t(b[18]) << 8) | b[19];
  *h = (uint32_t(b[20]) << 24) | (uint32_t(b[21]) << 16) | (uint32_t(b[22]) << 8) | b[23];
  return true;
}

TEST(PlotLossCli, EveryTermPanelAndTheSummary) {
  std::string csv;
  for (int t = 0; t < 60; ++t) {
    char b[160];
    // step, total, art_mask, flow, geo, prior_mask, lr, skipped
    std::snprintf(b, sizeof(b), "%d,%.4f,0.5,1.2,%.4f,0.69,0.00025,0\n", t, 100.0 - t, 1.0 - 0.01 * t);
    csv += b;
  }
  const std::string log = WriteTempFile("cli_loss.csv", csv), png = WriteTempFile("cli_loss.png", "");
  std::string out;
  ASSERT_EQ(RunCmd(kBin + " plot-loss " + log + ":run --out " + png + " --smooth 5", &out), 0) << out;
  EXPECT_NE(out.find("run: 60 steps, mean of the first 20 90.500, of the last 20 50.500"), std::string::npos) << out;
  uint32_t w = 0, h = 0;
  ASSERT_TRUE(PngSize(png, &w, &h));
  EXPECT_EQ(w, 3u * 430u);  // total + 4 terms + lr = 6 panels, 3 across, 2 rows
  EXPECT_EQ(h, 40u + 2u * 300u);
  ASSERT_EQ(RunCmd(kBin + " plot-loss " + log + " --out " + png + " --column 5", &out), 0) << out;
  ASSERT_TRUE(PngSize(png, &w, &h));
  EXPECT_EQ(w, 900u);  // one panel
  EXPECT_EQ(RunCmd(kBin + " plot-loss " + log + " --out " + png + " --column 9", &out), 2) << out;
  EXPECT_NE(out.find("--column 9 asked, the log has columns 1-7"), std::string::npos) << out;
}

// --amp of `d3flow eval` and `d3flow bench-slam` (SlamOptions::amp): an unknown value is a usage error naming the
// flag; fp16 on the CPU is refused before anything is read or run, saying what works there.
TEST(AmpCli, BadValuesNameTheFlag) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--amp"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --amp fp8", &out), 0) << out;
    EXPECT_NE(out.find("--amp"), std::string::npos) << out;
    EXPECT_NE(out.find("fp8"), std::string::npos) << out;
    EXPECT_EQ(RunCmd(kBin + cmd + " --amp fp16", &out), 2) << out;
    EXPECT_NE(out.find("--amp fp16 needs --device cuda"), std::string::npos) << out;
    EXPECT_NE(out.find("--amp bf16 or off on the CPU"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--amp"), std::string::npos) << out;
}

// --fused-projection of `d3flow eval` and `d3flow bench-slam` (SlamOptions::fused_projection): on | off, anything
// else is a usage error naming the flag; bench-slam prints the setting in its header (the A/B rows carry it), on
// by default since session 26.
TEST(FusedProjectionCli, ValuesAreOnOrOff) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--fused-projection"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16", &out), 0) << out;
  EXPECT_NE(out.find("fused projection on"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --fused-projection off",
                   &out), 0) << out;
  EXPECT_NE(out.find("fused projection off"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --fused-projection maybe", &out), 0) << out;
    EXPECT_NE(out.find("--fused-projection"), std::string::npos) << out;
    EXPECT_NE(out.find("maybe"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--fused-projection"), std::string::npos) << out;
}

// --cuda-graphs of `d3flow eval` and `d3flow bench-slam` (SlamOptions::cuda_graphs): on | off, anything else is a
// usage error naming the flag; on with a CPU device is refused by SlamOptions::Validate naming the field and the
// flag; bench-slam prints the setting in its header.
TEST(CudaGraphsCli, ValuesAreOnOrOffAndCudaOnly) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--cuda-graphs"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --cuda-graphs maybe", &out), 0) << out;
    EXPECT_NE(out.find("--cuda-graphs"), std::string::npos) << out;
    EXPECT_NE(out.find("maybe"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--cuda-graphs"), std::string::npos) << out;
  EXPECT_NE(RunCmd(kBin + " bench-slam --frames 2 --sizes 16x16 --device cpu --cuda-graphs on", &out), 0) << out;
  EXPECT_NE(out.find("SlamOptions::cuda_graphs"), std::string::npos) << out;
  EXPECT_NE(out.find("--cuda-graphs off"), std::string::npos) << out;
  EXPECT_NE(out.find("cuda graphs on"), std::string::npos) << out;  // the header, printed before the run
}

// --cudnn-benchmark of `d3flow eval` and `d3flow bench-slam` (SlamOptions::cudnn_benchmark): on | off, anything else
// is a usage error naming the flag; on with a CPU device is refused naming the field and the flag; bench-slam's
// header prints it and whether cuDNN may use TF32.
TEST(CudnnBenchmarkCli, ValuesAreOnOrOffAndCudaOnly) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--cudnn-benchmark"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --cudnn-benchmark maybe", &out), 0) << out;
    EXPECT_NE(out.find("--cudnn-benchmark"), std::string::npos) << out;
    EXPECT_NE(out.find("maybe"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--cudnn-benchmark"), std::string::npos) << out;
  EXPECT_NE(RunCmd(kBin + " bench-slam --frames 2 --sizes 16x16 --device cpu --cudnn-benchmark on", &out), 0) << out;
  EXPECT_NE(out.find("SlamOptions::cudnn_benchmark"), std::string::npos) << out;
  EXPECT_NE(out.find("--cudnn-benchmark off"), std::string::npos) << out;
  EXPECT_NE(out.find("cudnn benchmark on, cudnn tf32 "), std::string::npos) << out;
}

// --ba-graphs of `d3flow eval` and `d3flow bench-slam` (SlamOptions::ba_graphs): on | off, anything else is a usage
// error naming the flag; on with a CPU device is refused by SlamOptions::Validate naming the field and the flag;
// bench-slam prints the setting in its header (off by default).
TEST(BaGraphsCli, ValuesAreOnOrOffAndCudaOnly) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--ba-graphs"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --ba-graphs maybe", &out), 0) << out;
    EXPECT_NE(out.find("--ba-graphs"), std::string::npos) << out;
    EXPECT_NE(out.find("maybe"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--ba-graphs"), std::string::npos) << out;
  EXPECT_NE(RunCmd(kBin + " bench-slam --frames 2 --sizes 16x16 --device cpu --ba-graphs on", &out), 0) << out;
  EXPECT_NE(out.find("SlamOptions::ba_graphs"), std::string::npos) << out;
  EXPECT_NE(out.find("--ba-graphs off"), std::string::npos) << out;
  EXPECT_NE(out.find("ba graphs on"), std::string::npos) << out;  // the header, printed before the run
  EXPECT_NE(RunCmd(kBin + " bench-slam --frames 2 --sizes 16x16 --device cpu --cuda-graphs on", &out), 0) << out;
  EXPECT_NE(out.find("ba graphs off"), std::string::npos) << out;  // the default
}

// --encoder-graphs of `d3flow eval` and `d3flow bench-slam` (SlamOptions::encoder_graphs): on | off, anything else
// is a usage error naming the flag; on with a CPU device is refused by SlamOptions::Validate naming the field and
// the flag; bench-slam prints the setting in its header (auto by default) and what auto resolved to (off on the CPU).
TEST(EncoderGraphsCli, ValuesAreAutoOnOrOffAndOnIsCudaOnly) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--encoder-graphs"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --encoder-graphs maybe", &out), 0) << out;
    EXPECT_NE(out.find("--encoder-graphs"), std::string::npos) << out;
    EXPECT_NE(out.find("maybe"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--encoder-graphs"), std::string::npos) << out;
  EXPECT_NE(RunCmd(kBin + " bench-slam --frames 2 --sizes 16x16 --device cpu --encoder-graphs on", &out), 0) << out;
  EXPECT_NE(out.find("SlamOptions::encoder_graphs"), std::string::npos) << out;
  EXPECT_NE(out.find("--encoder-graphs off"), std::string::npos) << out;
  EXPECT_NE(out.find("encoder graphs on"), std::string::npos) << out;  // the header, printed before the run
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16", &out), 0) << out;
  EXPECT_NE(out.find("encoder graphs auto"), std::string::npos) << out;  // the default, in the header
  EXPECT_NE(out.find("net dtype float32, encoder graphs off"), std::string::npos) << out;  // auto on the CPU: off
}

// --frontend-corr of `d3flow eval` and `d3flow bench-slam` (SlamOptions::frontend_corr): auto | alt | volume |
// hybrid, anything else is a usage error naming the flag and the value; bench-slam prints the setting in its header
// (auto by default), what it resolved to per size (a 16x16 image: volume; and the net dtype auto's float32 on the
// CPU) and, with volumes (or hybrid's stored levels 1..3), the frontend's edge state peak.
TEST(FrontendCorrCli, ValuesAreAutoAltVolumeOrHybrid) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--frontend-corr"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --frontend-corr stored", &out), 0) << out;
    EXPECT_NE(out.find("--frontend-corr"), std::string::npos) << out;
    EXPECT_NE(out.find("stored"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--frontend-corr"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16", &out), 0) << out;
  EXPECT_NE(out.find("frontend corr auto"), std::string::npos) << out;
  EXPECT_NE(out.find("16x16: frontend corr volume, net dtype float32"), std::string::npos) << out;
  EXPECT_NE(out.find("frontend edge state peak"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --frontend-corr alt", &out), 0) << out;
  EXPECT_NE(out.find("frontend corr alt"), std::string::npos) << out;
  EXPECT_NE(out.find("16x16: frontend corr alt"), std::string::npos) << out;
  EXPECT_EQ(out.find("frontend edge state peak"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --frontend-corr volume", &out), 0)
      << out;
  EXPECT_NE(out.find("frontend corr volume"), std::string::npos) << out;
  EXPECT_NE(out.find("frontend edge state peak"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --frontend-corr hybrid", &out), 0)
      << out;
  EXPECT_NE(out.find("frontend corr hybrid"), std::string::npos) << out;  // the header
  EXPECT_NE(out.find("16x16: frontend corr hybrid"), std::string::npos) << out;
  EXPECT_NE(out.find("frontend edge state peak"), std::string::npos) << out;
  EXPECT_NE(out.find("(volume levels 1..3)"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("hybrid"), std::string::npos) << out;
}

// --dba-fused of `d3flow eval` and `d3flow bench-slam` (SlamOptions::dba_fused): on | off, anything else is a usage
// error naming the flag and the value; bench-slam prints the setting in its header (off by default) and runs with it
// on the CPU.
TEST(DbaFusedCli, ValuesAreOnOrOff) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--dba-fused"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --dba-fused maybe", &out), 0) << out;
    EXPECT_NE(out.find("--dba-fused"), std::string::npos) << out;
    EXPECT_NE(out.find("maybe"), std::string::npos) << out;
  }
  ASSERT_EQ(RunCmd(kBin + " eval --help", &out), 0) << out;
  EXPECT_NE(out.find("--dba-fused"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16", &out), 0) << out;
  EXPECT_NE(out.find("dba fused off"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --dba-fused on", &out), 0) << out;
  EXPECT_NE(out.find("dba fused on"), std::string::npos) << out;
}

// --alt-corr-kernel of `d3flow eval`, `d3flow bench-slam` and `d3flow bench-net` (ops::SetAltCorrLevelsKernel, the
// CUDA kernel of the on-the-fly correlation lookup): warp | tiled, anything else is a usage error naming the flag and
// the value; CUDA only: on the CPU both values run (the CPU lookup has one kernel), and bench-net prints the setting.
TEST(AltCorrKernelCli, ValuesAreWarpOrTiledAndANoOpOnTheCpu) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  EXPECT_NE(out.find("--alt-corr-kernel"), std::string::npos) << out;
  for (const std::string cmd : {" eval synth:nothing", " bench-slam --frames 2 --sizes 16x16", " bench-net --device cpu"}) {
    SCOPED_TRACE(cmd);
    EXPECT_NE(RunCmd(kBin + cmd + " --alt-corr-kernel fastest", &out), 0) << out;
    EXPECT_NE(out.find("--alt-corr-kernel"), std::string::npos) << out;
    EXPECT_NE(out.find("fastest"), std::string::npos) << out;
  }
  for (const std::string cmd : {" eval --help", " bench-net --help"}) {
    ASSERT_EQ(RunCmd(kBin + cmd, &out), 0) << out;
    EXPECT_NE(out.find("--alt-corr-kernel"), std::string::npos) << cmd << ": " << out;
    EXPECT_NE(out.find("CUDA only"), std::string::npos) << cmd << ": " << out;
  }
  for (const std::string k : {"warp", "tiled"}) {
    SCOPED_TRACE(k);
    ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --frontend-corr alt --alt-corr-kernel " + k,
                     &out),
              0)
        << out;
    EXPECT_NE(out.find("16x16: frontend corr alt"), std::string::npos) << out;
    EXPECT_NE(out.find("alt corr kernel " + k + "\n"), std::string::npos) << out;  // what bench-slam ran, per size
    ASSERT_EQ(RunCmd(kBin + " bench-net --device cpu --slam-pass 16x16 --edges 2 --repeats 1 --alt-corr-kernel " + k,
                     &out),
              0)
        << out;
    EXPECT_NE(out.find("alt corr kernel " + k), std::string::npos) << out;
  }
}

// --keyframe-every of `d3flow bench-slam`: -1 (the default) resolves to the weights' motion filter (0) with --weights
// (issue 18's setting) and to a forced keyframe every 4 frames with random weights; the header says which; < -1 is
// refused naming the flag.
TEST(BenchSlamCli, KeyframeEveryAutoFollowsTheWeights) {
  std::string out;
  if (RunCmd(kBin + " bench-slam --help", &out) != 0) GTEST_SKIP() << "no bench-slam in this build";
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16", &out), 0) << out;
  EXPECT_NE(out.find("keyframe every 4 frames (auto: forced, random weights)"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --keyframe-every 2", &out), 0) << out;
  EXPECT_NE(out.find("keyframe every 2 frames, torch"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-slam --device cpu --frames 3 --sizes 32x32 --weights " + std::string(D3FLOW_SOURCE_DIR) +
                       "/models/d3flow_h200_run16a.pt",
                   &out),
            0)
      << out;
  EXPECT_NE(out.find("keyframe every 0 frames (auto: the weights' motion filter)"), std::string::npos) << out;
  EXPECT_NE(out.find("filter 0.3 (weights)"), std::string::npos) << out;  // the recorded settings ran
  EXPECT_NE(RunCmd(kBin + " bench-slam --device cpu --frames 2 --sizes 16x16 --keyframe-every -2", &out), 0) << out;
  EXPECT_NE(out.find("--keyframe-every"), std::string::npos) << out;
}

// --cudnn-benchmark of `d3flow bench-net` (cuDNN's autotuner for the run; issue 18): on | off (default, printed in
// the --slam-pass header), anything else is a usage error; on is CUDA only, refused on the CPU naming the flag.
TEST(BenchNetCli, CudnnBenchmarkIsOnOrOffAndCudaOnly) {
  std::string out;
  if (RunCmd(kBin + " bench-net --help", &out) != 0) GTEST_SKIP() << "no bench-net in this build";
  EXPECT_NE(out.find("--cudnn-benchmark"), std::string::npos) << out;
  EXPECT_NE(RunCmd(kBin + " bench-net --device cpu --cudnn-benchmark maybe", &out), 0) << out;
  EXPECT_NE(out.find("--cudnn-benchmark"), std::string::npos) << out;
  EXPECT_NE(RunCmd(kBin + " bench-net --device cpu --slam-pass 16x16 --edges 2 --repeats 1 --cudnn-benchmark on", &out),
            0)
      << out;
  EXPECT_NE(out.find("--cudnn-benchmark"), std::string::npos) << out;
  EXPECT_NE(out.find("--device cuda"), std::string::npos) << out;
  ASSERT_EQ(RunCmd(kBin + " bench-net --device cpu --slam-pass 16x16 --edges 2 --repeats 1", &out), 0) << out;
  EXPECT_NE(out.find("cudnn benchmark off"), std::string::npos) << out;
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
