// Prior masks for the self-supervised losses, recorded in the shard with their kind.
// Convention: prior_mask 1 = static background, 0 = foreground / potentially dynamic.
//   object   : the generator's object mask (every box, static or moving) -- a stand-in for the DINO foreground
//              on synthetic data, which it resembles (objects vs. room/street), NOT a real DINO output.
//   saliency : OpenCV saliency (StaticSaliencyFineGrained) thresholded with Otsu; salient = foreground.
//   dino     : seam for the DINO foreground prior (torch); RegisterPriorProvider("dino", ...) from the module
//              that implements it, and `prepare --prior dino` uses it without changes here.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "dataloader/image.h"

namespace d3flow {
namespace data {

struct PriorInput {
  const ImageU8* rgb = nullptr;          // [H,W,3] RGB at the stored resolution
  const ImageU8* object_mask = nullptr;  // [H,W,1] instance ids (0 = background), when the dataset has one
};

class PriorMaskProvider {
 public:
  virtual ~PriorMaskProvider() = default;
  virtual std::string kind() const = 0;
  virtual bool needs_object_mask() const { return false; }
  // Returns u8 [H,W,1] with 1 = static background, 0 = foreground. Throws InvalidArgument on missing input.
  // One provider is used by one thread at a time (prepare makes one per worker).
  virtual ImageU8 Compute(const PriorInput& in) = 0;
};

using PriorFactory = std::function<std::unique_ptr<PriorMaskProvider>()>;

// Registers (or replaces) a provider kind, e.g. "dino". Thread-safe.
void RegisterPriorProvider(const std::string& kind, PriorFactory factory);
// "object" and "saliency" (OpenCV builds) are built in. InvalidArgument naming the kind and the known ones.
std::unique_ptr<PriorMaskProvider> MakePriorProvider(const std::string& kind);
std::vector<std::string> PriorKinds();

// IoU of the foreground (value 0) of two prior masks of equal size; 1 when both are empty.
double ForegroundIoU(const ImageU8& prior_a, const ImageU8& prior_b);

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
std::unique_ptr<PriorMaskProvider> MakeSaliencyPrior();  // saliency_prior.cc
#endif

}  // namespace data
}  // namespace d3flow
