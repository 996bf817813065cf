// npy/npz: round trips, stored and deflate members, NumPy interop (when python3 + numpy exist), bad files.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/npy.h"
#include "tests/dataloader/test_util.h"

namespace d3flow {
namespace data {
namespace {

TEST(NpyTest, RoundTripDtypesAndShapes) {
  testing::ScratchDir dir("npy");
  std::vector<float> f = {1.5f, -2.f, 3.25f, 4.f, 5.f, 6.f};
  WriteNpy(dir.path + "/f.npy", MakeNpy<float>({2, 3}, f.data()));
  NpyArray a = ReadNpy(dir.path + "/f.npy");
  EXPECT_EQ(a.dtype, "<f4");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.ToFloat("f"), f);
  std::vector<uint16_t> u = {1, 65535, 7};
  WriteNpy(dir.path + "/u.npy", MakeNpy<uint16_t>({3}, u.data()));
  a = ReadNpy(dir.path + "/u.npy");
  EXPECT_EQ(a.ShapeString(), "(3)");
  EXPECT_EQ(a.ToDouble("u")[1], 65535.0);
  EXPECT_THROW(a.as<float>("u.npy"), InvalidArgument);
  double s = 3.0;
  WriteNpy(dir.path + "/s.npy", MakeNpy<double>({}, &s));
  EXPECT_EQ(ReadNpy(dir.path + "/s.npy").ToDouble("s")[0], 3.0);
}

TEST(NpyTest, NpzStoredAndDeflate) {
  testing::ScratchDir dir("npz");
  std::vector<double> big(5000);
  for (size_t i = 0; i < big.size(); ++i) big[i] = double(i % 17);
  std::vector<int32_t> small = {1, 2, 3, 4};
  for (bool deflate : {false, true}) {
    const std::string p = dir.path + (deflate ? "/d.npz" : "/s.npz");
    WriteNpz(p, {{"big", MakeNpy<double>({50, 100}, big.data())}, {"small", MakeNpy<int32_t>({2, 2}, small.data())}},
             deflate);
    auto m = ReadNpz(p);
    ASSERT_EQ(m.size(), 2u);
    EXPECT_EQ(m["big"].ToDouble("big"), big);
    EXPECT_EQ(m["small"].shape, (std::vector<int64_t>{2, 2}));
  }
  EXPECT_LT(ReadFileBytes(dir.path + "/d.npz").size(), ReadFileBytes(dir.path + "/s.npz").size() / 4);
}

TEST(NpyTest, NumpyInterop) {
  const std::string py = D3FLOW_TEST_PYTHON;
  if (py.empty() || std::system((py + " -c 'import numpy' 2>/dev/null").c_str()) != 0) GTEST_SKIP() << "no numpy";
  testing::ScratchDir dir("npz_py");
  // NumPy writes (savez_compressed: deflate + zip64 local headers; savez: stored) and we read.
  const std::string script = dir.path + "/w.py";
  std::ofstream(script) << "import numpy as np, sys\n"
                           "d = sys.argv[1]\n"
                           "a = np.arange(12, dtype=np.float32).reshape(3, 4)\n"
                           "np.savez_compressed(d + '/c.npz', a=a, b=np.array([1, 2], dtype=np.int64))\n"
                           "np.savez(d + '/s.npz', a=a)\n"
                           "np.save(d + '/h.npy', np.array([0.5, -2], dtype=np.float16))\n"
                           "x = np.load(d + '/ours.npz')\n"
                           "assert x['k'].dtype == np.uint8 and x['k'].shape == (2, 3) and x['k'].sum() == 15, x['k']\n";
  std::vector<uint8_t> k = {0, 1, 2, 3, 4, 5};
  WriteNpz(dir.path + "/ours.npz", {{"k", MakeNpy<uint8_t>({2, 3}, k.data())}}, true);
  ASSERT_EQ(std::system((py + " " + script + " " + dir.path).c_str()), 0);
  auto c = ReadNpz(dir.path + "/c.npz");
  EXPECT_EQ(c["a"].ToFloat("a")[11], 11.f);
  EXPECT_EQ(c["b"].dtype, "<i8");
  EXPECT_EQ(ReadNpz(dir.path + "/s.npz")["a"].shape, (std::vector<int64_t>{3, 4}));
  EXPECT_EQ(ReadNpy(dir.path + "/h.npy").ToFloat("h")[1], -2.f);
}

TEST(NpyTest, CorruptFilesNameTheFile) {
  testing::ScratchDir dir("npy_bad");
  WriteTextFile(dir.path + "/x.npy", "garbage");
  try {
    ReadNpy(dir.path + "/x.npy");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("x.npy"), std::string::npos);
  }
  std::vector<float> f(100, 1.f);
  auto bytes = EncodeNpy(MakeNpy<float>({10, 10}, f.data()));
  bytes.resize(bytes.size() - 10);
  WriteFileBytes(dir.path + "/t.npy", bytes);
  EXPECT_THROW(ReadNpy(dir.path + "/t.npy"), IoError);
  EXPECT_THROW(ReadNpz(dir.path + "/x.npy"), IoError);
  EXPECT_THROW(ReadNpy(dir.path + "/missing.npy"), IoError);
}

}  // namespace
}  // namespace data
}  // namespace d3flow
