// Prior-mask registry and the built-in object prior.
#include "dataloader/priors.h"

#include <map>
#include <mutex>

#include "common/error.h"

namespace d3flow {
namespace data {

namespace {

class ObjectPrior : public PriorMaskProvider {
 public:
  std::string kind() const override { return "object"; }
  bool needs_object_mask() const override { return true; }
  ImageU8 Compute(const PriorInput& in) override {
    if (!in.object_mask || in.object_mask->empty())
      throw InvalidArgument("prior 'object' needs the dataset's object mask (generator output); use --prior saliency");
    ImageU8 out(in.object_mask->width, in.object_mask->height, 1);
    for (size_t i = 0; i < out.size(); ++i) out.data[i] = in.object_mask->data[i] == 0 ? 1 : 0;
    return out;
  }
};

std::mutex& RegistryMutex() {
  static std::mutex m;
  return m;
}
std::map<std::string, PriorFactory>& Registry() {
  static std::map<std::string, PriorFactory> r;
  return r;
}

}  // namespace

void RegisterPriorProvider(const std::string& kind, PriorFactory factory) {
  std::lock_guard<std::mutex> l(RegistryMutex());
  Registry()[kind] = std::move(factory);
}

std::vector<std::string> PriorKinds() {
  std::vector<std::string> k = {"object"};
#ifdef D3FLOW_DATALOADER_HAS_OPENCV
  k.push_back("saliency");
#endif
  std::lock_guard<std::mutex> l(RegistryMutex());
  for (const auto& e : Registry())
    if (e.first != "object" && e.first != "saliency") k.push_back(e.first);
  return k;
}

std::unique_ptr<PriorMaskProvider> MakePriorProvider(const std::string& kind) {
  {
    std::lock_guard<std::mutex> l(RegistryMutex());
    auto it = Registry().find(kind);
    if (it != Registry().end()) return it->second();
  }
  if (kind == "object") return std::make_unique<ObjectPrior>();
#ifdef D3FLOW_DATALOADER_HAS_OPENCV
  if (kind == "saliency") return MakeSaliencyPrior();
#endif
  std::string known;
  for (const auto& k : PriorKinds()) known += (known.empty() ? "" : ", ") + k;
  if (kind == "dino")
    throw InvalidArgument("prior 'dino' is not available in this build (no provider registered; known: " + known + ")");
  throw InvalidArgument("unknown prior '" + kind + "' (known: " + known + ")");
}

double ForegroundIoU(const ImageU8& a, const ImageU8& b) {
  if (a.size() != b.size()) throw InvalidArgument("ForegroundIoU: masks differ in size");
  size_t inter = 0, uni = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const bool fa = a.data[i] == 0, fb = b.data[i] == 0;
    inter += fa && fb;
    uni += fa || fb;
  }
  return uni == 0 ? 1.0 : double(inter) / double(uni);
}

}  // namespace data
}  // namespace d3flow
