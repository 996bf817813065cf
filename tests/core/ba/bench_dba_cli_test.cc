// `d3flow bench-dba` (cli/cmd_bench_dba.cc) as a user runs it, on the CPU: the markdown table (a header and one row
// per map size x edge count, FastStep vs the fused step, the kernel columns n/a off CUDA, the max abs differences
// small) and the usage errors of its options.
#include <gtest/gtest.h>

#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace d3flow {
namespace {

const std::string kBin = D3FLOW_BIN;

int RunCmd(const std::string& cmd, std::string* out) {
  out->clear();
  FILE* f = popen((cmd + " 2>&1").c_str(), "r");
  if (f == nullptr) return -1;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), f)) > 0) out->append(buf, n);
  const int st = pclose(f);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

std::vector<std::string> TableRows(const std::string& out) {
  std::vector<std::string> rows;
  std::istringstream in(out);
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("| ", 0) == 0 && line.rfind("| maps", 0) != 0) rows.push_back(line);
  return rows;
}

std::vector<std::string> Cells(const std::string& row) {
  std::vector<std::string> cells;
  std::istringstream in(row);
  std::string c;
  while (std::getline(in, c, '|')) {
    const auto b = c.find_first_not_of(' '), e = c.find_last_not_of(' ');
    if (b != std::string::npos) cells.push_back(c.substr(b, e - b + 1));
  }
  return cells;
}

TEST(BenchDbaCli, PrintsTheTableOnCpu) {
  std::string out;
  ASSERT_EQ(RunCmd(kBin + " bench-dba --device cpu --sizes 6x8,5x7 --edges 20,30 --frames 8 --fixed 1 "
                          "--repeats 1 --warmup 0",
                   &out),
            0)
      << out;
  EXPECT_NE(out.find("P = 7 free poses"), std::string::npos) << out;
  EXPECT_NE(out.find("| maps | hw | edges | P | FastStep | fused |"), std::string::npos) << out;
  const auto rows = TableRows(out);
  ASSERT_EQ(rows.size(), 4u) << out;
  const char* expect[4][3] = {{"6x8", "48", "20"}, {"6x8", "48", "30"}, {"5x7", "35", "20"}, {"5x7", "35", "30"}};
  for (size_t r = 0; r < rows.size(); ++r) {
    const auto c = Cells(rows[r]);
    ASSERT_EQ(c.size(), 17u) << rows[r];
    EXPECT_EQ(c[0], expect[r][0]);
    EXPECT_EQ(c[1], expect[r][1]);
    EXPECT_EQ(c[2], expect[r][2]);
    EXPECT_EQ(c[3], "7");
    EXPECT_GT(std::atof(c[4].c_str()), 0.0);  // FastStep ms
    EXPECT_GT(std::atof(c[5].c_str()), 0.0);  // fused ms
    for (int k = 7; k <= 14; ++k) EXPECT_EQ(c[k], "n/a") << k;  // the CUDA-only columns
    EXPECT_LT(std::atof(c[15].c_str()), 1e-3) << rows[r];  // max abs d poses (float32)
    EXPECT_LT(std::atof(c[16].c_str()), 1e-3) << rows[r];  // max abs d disps
  }
}

TEST(BenchDbaCli, UsageErrorsNameTheOption) {
  std::string out;
  ASSERT_EQ(RunCmd(kBin + " bench-dba --help", &out), 0) << out;
  for (const char* opt : {"--sizes", "--edges", "--frames", "--fixed", "--batch", "--repeats", "--device", "--dtype"})
    EXPECT_NE(out.find(opt), std::string::npos) << opt;
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"--sizes 30x40,oops", "--sizes"}, {"--edges 0", "--edges"},     {"--frames 4 --edges 13", "--edges"},
      {"--fixed 12", "--fixed"},         {"--device gpu", "--device"}, {"--dtype half", "--dtype"},
      {"--repeats 0", "--repeats"}};
  for (const auto& b : bad) {
    SCOPED_TRACE(b.first);
    EXPECT_NE(RunCmd(kBin + " bench-dba --device cpu " + b.first, &out), 0) << out;
    EXPECT_NE(out.find(b.second), std::string::npos) << out;
  }
}

}  // namespace
}  // namespace d3flow
