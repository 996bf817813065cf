// The "dino" prior through priors.h's registry: weights from the options or $D3FLOW_DINO_WEIGHTS, masks at the
// frame's resolution in {0, 1}, errors naming the option or the file.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "common/error.h"
#include "core/dino/state_dict.h"
#include "core/dino/vit.h"
#include "dataloader/priors.h"
#include "dataloader/dino_prior.h"
#include "dataloader/synth.h"

namespace d3flow {
namespace data {
namespace {

std::string WriteWeights() {
  const std::string p =
      (std::filesystem::temp_directory_path() / ("d3flow_dino_prior_" + std::to_string(::getpid()) + ".pth")).string();
  dino::DinoVit m(dino::VitConfig::Small16());
  dino::StateDict sd;
  for (const auto& e : m->named_parameters()) sd.emplace_back(e.key(), e.value().detach());
  dino::WriteTorchStateDict(p, sd, true);
  return p;
}

TEST(DinoPrior, RegisteredProviderMakesMasksAtFrameResolution) {
  const std::string w = WriteWeights();
  DinoPriorOptions o;
  o.weights = w;
  o.device = "cpu";
  o.mask.num_clusters = 4;
  o.mask.window_frames = 3;
  RegisterDinoPrior(o);
  const auto kinds = PriorKinds();
  EXPECT_NE(std::find(kinds.begin(), kinds.end(), "dino"), kinds.end());
  auto prior = MakePriorProvider("dino");
  EXPECT_EQ(prior->kind(), "dino");
  SynthOptions so;
  so.width = 96;
  so.height = 64;
  so.num_frames = 4;
  so.num_dynamic_objects = 1;
  const SynthScene sc(so);
  for (int i = 0; i < 4; ++i) {
    const ImageU8 rgb = sc.Render(i).left;
    PriorInput in;
    in.rgb = &rgb;
    const ImageU8 m = prior->Compute(in);
    EXPECT_EQ(m.width, 96);
    EXPECT_EQ(m.height, 64);
    EXPECT_EQ(m.channels, 1);
    size_t fg = 0;
    for (uint8_t v : m.data) {
      EXPECT_LE(v, 1);
      fg += v == 0;
    }
    std::printf("dino prior frame %d: %zu of %zu pixels foreground (random ViT weights: geometry only)\n", i, fg,
                m.size());
  }
  PriorInput none;
  EXPECT_THROW(prior->Compute(none), InvalidArgument);
  std::remove(w.c_str());
}

TEST(DinoPrior, WeightsFromEnvironmentAndErrors) {
  DinoPriorOptions o;
  o.device = "cpu";
  ::unsetenv("D3FLOW_DINO_WEIGHTS");
  RegisterDinoPrior(o);
  try {
    MakePriorProvider("dino");
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("weights"), std::string::npos) << e.what();
  }
  ::setenv("D3FLOW_DINO_WEIGHTS", "/nonexistent/dino.pth", 1);
  try {
    MakePriorProvider("dino");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_EQ(e.path(), "/nonexistent/dino.pth");
  }
  const std::string w = WriteWeights();
  ::setenv("D3FLOW_DINO_WEIGHTS", w.c_str(), 1);
  EXPECT_NO_THROW(MakePriorProvider("dino"));
  ::unsetenv("D3FLOW_DINO_WEIGHTS");
  o.device = "tpu";
  o.weights = w;
  RegisterDinoPrior(o);
  EXPECT_THROW(MakePriorProvider("dino"), InvalidArgument);
  std::remove(w.c_str());
}

}  // namespace
}  // namespace data
}  // namespace d3flow
