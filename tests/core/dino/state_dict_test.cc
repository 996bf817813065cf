// torch.save zip reader/writer: round trips (OrderedDict and dict), interop with LibTorch's own pickle_save /
// pickle_load, and errors that name the file.
#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include <cstdio>
#include <fstream>

#include "common/error.h"
#include "core/dino/state_dict.h"
#include "tests/core/dino/test_util.h"

namespace d3flow {
namespace dino {
namespace {

StateDict Sample() {
  torch::manual_seed(3);
  return {{"a.weight", torch::randn({3, 4})},
          {"a.bias", torch::randn({4}).to(torch::kDouble)},
          {"count", torch::tensor({7, -2, 1 << 20}, torch::kLong)},
          {"half", torch::randn({2, 2}).to(torch::kHalf)},
          {"flags", torch::tensor({1, 0, 1}, torch::kUInt8)},
          {"empty", torch::zeros({0, 5})},
          {"scalar", torch::tensor(2.5f)}};
}

void ExpectSame(const StateDict& a, const StateDict& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].first, b[i].first);
    EXPECT_EQ(a[i].second.scalar_type(), b[i].second.scalar_type()) << a[i].first;
    EXPECT_EQ(a[i].second.sizes(), b[i].second.sizes()) << a[i].first;
    EXPECT_TRUE(torch::equal(a[i].second, b[i].second)) << a[i].first;
  }
}

TEST(StateDict, RoundTripOrderedDictAndDict) {
  for (bool ordered : {true, false}) {
    const std::string p = testing::ScratchFile(ordered ? "od" : "d");
    WriteTorchStateDict(p, Sample(), ordered);
    ExpectSame(ReadTorchStateDict(p), Sample());
    std::remove(p.c_str());
  }
}

TEST(StateDict, LibTorchReadsOurPlainDict) {
  // LibTorch's own reader (PyTorchStreamReader + Unpickler, CRC checks) accepts the zip and pickle we write.
  const std::string p = testing::ScratchFile("interop");
  WriteTorchStateDict(p, Sample(), /*ordered_dict=*/false);
  std::ifstream f(p, std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  const c10::IValue v = torch::pickle_load(bytes);
  ASSERT_TRUE(v.isGenericDict());
  const auto d = v.toGenericDict();
  EXPECT_EQ(d.size(), Sample().size());
  for (const auto& e : Sample()) EXPECT_TRUE(torch::equal(d.at(e.first).toTensor(), e.second)) << e.first;
  std::remove(p.c_str());
}

TEST(StateDict, ReadsLibTorchPickleSave) {
  c10::Dict<std::string, at::Tensor> d;
  for (const auto& e : Sample()) d.insert(e.first, e.second);
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(d));
  const std::string p = testing::ScratchFile("pickle_save");
  std::ofstream(p, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
  const StateDict got = ReadTorchStateDict(p);
  ASSERT_EQ(got.size(), Sample().size());
  for (const auto& e : Sample()) {
    bool found = false;
    for (const auto& g : got)
      if (g.first == e.first) found = torch::equal(g.second, e.second);
    EXPECT_TRUE(found) << e.first;
  }
  std::remove(p.c_str());
}

TEST(StateDict, OfficialLayoutOrderIsKept) {
  const std::string p = testing::ScratchFile("official");
  const StateDict sd = testing::OfficialLayout(16);
  WriteTorchStateDict(p, sd, true);
  const StateDict got = ReadTorchStateDict(p);
  ASSERT_EQ(got.size(), sd.size());
  EXPECT_EQ(got.front().first, "cls_token");
  EXPECT_EQ(got.back().first, "norm.bias");
  std::printf("official ViT-S/16 layout: %zu tensors, file %lld bytes\n", got.size(),
              (long long)std::filesystem::file_size(p));
  std::remove(p.c_str());
}

TEST(StateDict, ErrorsNameTheFile) {
  const std::string p = testing::ScratchFile("bad");
  EXPECT_THROW(ReadTorchStateDict(p + ".missing"), IoError);
  std::ofstream(p, std::ios::binary) << "\x80\x02}q\x00.";  // legacy (non-zip) pickle stream
  try {
    ReadTorchStateDict(p);
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("legacy"), std::string::npos) << e.what();
    EXPECT_EQ(e.path(), p);
  }
  WriteTorchStateDict(p, Sample(), true);
  std::filesystem::resize_file(p, std::filesystem::file_size(p) - 30);  // cut into the central directory
  EXPECT_THROW(ReadTorchStateDict(p), IoError);
  std::remove(p.c_str());
}

TEST(StateDict, StripPrefixes) {
  StateDict sd = {{"module.backbone.x", torch::zeros({1})}, {"backbone.y", torch::zeros({1})}, {"z", torch::zeros({1})}};
  sd = StripPrefixes(StripPrefixes(sd, {"module."}), {"backbone."});
  EXPECT_EQ(sd[0].first, "x");
  EXPECT_EQ(sd[1].first, "y");
  EXPECT_EQ(sd[2].first, "z");
}

}  // namespace
}  // namespace dino
}  // namespace d3flow
