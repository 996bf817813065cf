// "dino" PriorMaskProvider: one DinoForeground (online clustering) per provider, i.e. per sequence in prepare.
#include "dataloader/dino_prior.h"

#include <torch/torch.h>

#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/priors.h"

namespace d3flow {
namespace data {

namespace {

// Loaded models by (path, key, device), so prepare's workers share one copy.
dino::DinoVit SharedModel(const std::string& path, const std::string& key, const c10::Device& dev) {
  static std::mutex m;
  static std::map<std::string, dino::DinoVit> cache;
  std::lock_guard<std::mutex> l(m);
  const std::string id = path + "|" + key + "|" + dev.str();
  auto it = cache.find(id);
  if (it != cache.end()) return it->second;
  dino::DinoVit model = dino::LoadDinoVit(path, key);
  model->to(dev);
  model->eval();
  cache.emplace(id, model);
  return model;
}

class DinoPrior : public PriorMaskProvider {
 public:
  explicit DinoPrior(DinoPriorOptions o) : o_(std::move(o)) {}
  std::string kind() const override { return "dino"; }
  ImageU8 Compute(const PriorInput& in) override {
    if (!in.rgb || in.rgb->empty() || in.rgb->channels != 3)
      throw InvalidArgument("prior 'dino' needs an RGB frame [H,W,3]");
    if (!fg_) {
      const c10::Device dev = dino::ParseDevice(o_.device);
      fg_ = std::make_unique<dino::DinoForeground>(SharedModel(o_.weights, o_.checkpoint_key, dev), o_.mask, dev);
    }
    const ImageU8& im = *in.rgb;
    const at::Tensor rgb = torch::from_blob(const_cast<uint8_t*>(im.data.data()), {im.height, im.width, 3},
                                            torch::kUInt8);
    const at::Tensor mask = fg_->AddFrame(rgb, im.height, im.width).contiguous();  // [H,W] u8, 1 = background
    ImageU8 out(im.width, im.height, 1);
    std::memcpy(out.data.data(), mask.data_ptr<uint8_t>(), out.size());
    return out;
  }

 private:
  DinoPriorOptions o_;
  std::unique_ptr<dino::DinoForeground> fg_;
};

}  // namespace

std::string ResolveDinoWeights(const DinoPriorOptions& o) {
  if (!o.weights.empty()) return o.weights;
  const char* env = std::getenv("D3FLOW_DINO_WEIGHTS");
  return env ? std::string(env) : std::string();
}

void DinoPriorOptions::Validate() const {
  if (ResolveDinoWeights(*this).empty())
    throw InvalidArgument(OptionError("DinoPriorOptions", "weights", "''",
                                      "a DINO checkpoint path (--dino-weights or $D3FLOW_DINO_WEIGHTS), e.g. "
                                      "dino_deitsmall8_pretrain.pth; nothing is downloaded"));
  dino::ParseDevice(device);
  mask.Validate();
}

void RegisterDinoPrior(const DinoPriorOptions& options) {
  RegisterPriorProvider("dino", [options]() -> std::unique_ptr<PriorMaskProvider> {
    DinoPriorOptions o = options;
    o.weights = ResolveDinoWeights(options);
    o.Validate();
    if (!IsFile(o.weights)) throw IoError(o.weights, "DINO checkpoint not found");
    return std::make_unique<DinoPrior>(o);
  });
}

}  // namespace data
}  // namespace d3flow
