// Errors a user can hit on the GPU path, before any work: --device cuda without a visible GPU (or a LibTorch
// without CUDA), a malformed device, and weights of another variant than --variant asks for (SF-only weights given
// to the full model, and the reverse), through eval::RunSequence (d3flow eval) and eval::CheckWeights (serve).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <string>

#include "common/error.h"
#include "core/net/weights.h"
#include "dataloader/synth.h"
#include "evaluator/slam_runner.h"

namespace d3flow {
namespace eval {
namespace {

namespace fs = std::filesystem;

std::string ErrorOf(const std::function<void()>& f) {
  try {
    f();
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

data::Sequence TinySequence() {
  data::SynthOptions o;
  o.width = 64;
  o.height = 48;
  o.num_frames = 4;
  return data::SynthScene(o).AsSequence("tiny");
}

std::string SaveWeights(bool dynamic_branch, const std::string& name) {
  net::D3FlowNetOptions no;
  no.alt_corr = true;
  no.upsample = false;
  no.dynamic_branch = dynamic_branch;
  net::D3FlowNet model(no);
  const std::string p = (fs::temp_directory_path() / (name + "_" + std::to_string(::getpid()) + ".pt")).string();
  net::SaveCheckpoint(model, p);
  return p;
}

TEST(CheckDevice, CudaWithoutVisibleGpuSaysWhatToDo) {
  EXPECT_EQ(ErrorOf([] { CheckDevice("cpu"); }), "");
  if (torch::cuda::is_available()) {
    EXPECT_EQ(ErrorOf([] { CheckDevice("cuda"); }), "");
    const std::string e = ErrorOf([] { CheckDevice("cuda:97"); });
    EXPECT_NE(e.find("--device cuda:97: only "), std::string::npos) << e;
    return;
  }
  const std::string e = ErrorOf([] { CheckDevice("cuda"); });
  ASSERT_FALSE(e.empty()) << "--device cuda accepted without a GPU";
  EXPECT_NE(e.find("--device cuda: "), std::string::npos) << e;
  EXPECT_TRUE(e.find("no CUDA GPU is visible") != std::string::npos || e.find("has no CUDA") != std::string::npos) << e;
  EXPECT_NE(e.find("--device cpu"), std::string::npos) << e;
  // The same error reaches d3flow eval: RunSequence checks the device before it loads or runs anything.
  SlamRunOptions o;
  o.oracle = true;
  o.slam.device = "cuda:0";
  const data::Sequence seq = TinySequence();
  const std::string r = ErrorOf([&] { RunSequence(seq, o); });
  EXPECT_NE(r.find("--device cuda:0: "), std::string::npos) << r;
}

TEST(CheckDevice, MalformedDeviceNamesTheForms) {
  for (const char* d : {"gpu", "cuda:", "cuda:x", "cuda:-1", ""}) {
    const std::string e = ErrorOf([d] { CheckDevice(d); });
    EXPECT_NE(e.find("expected cpu, cuda or cuda:N"), std::string::npos) << d << ": " << e;
  }
}

TEST(CheckWeights, StaticFlowOnlyWeightsForTheFullModel) {
  const std::string sf = SaveWeights(false, "d3flow_sf_weights");
  const std::string full = SaveWeights(true, "d3flow_full_weights");
  // auto: as the checkpoint says (the earlier behaviour), both load.
  EXPECT_EQ(ErrorOf([&] { CheckWeights(sf, "auto"); }), "");
  EXPECT_EQ(ErrorOf([&] { CheckWeights(full, "full"); }), "");
  EXPECT_EQ(ErrorOf([&] { CheckWeights(sf, "sf"); }), "");
  const std::string e = ErrorOf([&] { CheckWeights(sf, "full"); });
  EXPECT_NE(e.find(sf + ": static-flow-only (sf) weights"), std::string::npos) << e;
  EXPECT_NE(e.find("--variant full"), std::string::npos) << e;
  const std::string e2 = ErrorOf([&] { CheckWeights(full, "sf"); });
  EXPECT_NE(e2.find(full + ": weights with the dynamic branch"), std::string::npos) << e2;
  // d3flow eval --variant df --weights sf.pt: the run stops at the weights, naming the file.
  SlamRunOptions o;
  o.weights = sf;
  o.variant = "df";
  const data::Sequence seq = TinySequence();
  const std::string r = ErrorOf([&] { RunSequence(seq, o); });
  EXPECT_NE(r.find(sf + ": static-flow-only (sf) weights"), std::string::npos) << r;
  EXPECT_NE(r.find("--variant df"), std::string::npos) << r;
  o.variant = "everything";
  EXPECT_NE(ErrorOf([&] { RunSequence(seq, o); }).find("variant"), std::string::npos);
  fs::remove(sf);
  fs::remove(full);
}

}  // namespace
}  // namespace eval
}  // namespace d3flow
