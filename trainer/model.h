// The trainable model behind the trainer: an interface the real D3FlowNet plugs into, plus a tiny model that
// exercises the distributed / checkpoint machinery and the losses in seconds on a CPU.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <torch/nn/module.h>

#include "core/losses/losses.h"
#include "trainer/data.h"

namespace d3flow {
namespace train {

struct ModelOptions {
  std::string kind = "d3flow";  // d3flow (D3FlowNet; needs d3flow_net) | tiny
  int64_t iters = 15;           // update iterations per forward, >= 1 (DROID trains with 15)
  bool static_flow_only = false;  // SF ablation: the model's dynamic flow is not used (F_o = F_s)
  double initial_mask_logit = 0.0;   // D3FlowNet: mask logits at iteration 0 (0: M_d = 0.5)
  bool zero_init_dynamic_heads = true;  // D3FlowNet: F_d and mask-delta heads start at zero (random init only)
  bool art_from_dynamic_flow = true;    // D3FlowNet: M_art from the network's F_d (losses::Estimate::dynamic_flow);
                                        // false: from F_o vs the flow induced by the upsampled depth (before)
  int64_t ba_fixed_frames = 2;  // D3FlowNet: leading frames whose poses the training DBA holds (DROID: 2; 1 lets
                                // frame 1 leave its epipolar init -- the photometric objective is scale-free)
  void Validate() const;
};

class Model {
 public:
  virtual ~Model() = default;
  virtual torch::nn::Module& module() = 0;
  virtual std::string name() const = 0;
  // One estimate per update iteration at the batch's image resolution (losses::Estimate). batch tensors must be
  // on the module's device.
  virtual std::vector<losses::Estimate> Forward(const Batch& batch) = 0;
  // The network's own upsampled disparity resolution must equal the images'; models check it.
};

// Throws InvalidArgument naming ModelOptions::kind when that model is not built in.
std::unique_ptr<Model> MakeModel(const ModelOptions& options);

// Whether D3FlowNet is compiled into this build.
bool HaveD3FlowNet();

// The compute device of a `--device auto | cpu | cuda` option (train, overfit, mask-iou): CUDA device `index` when
// asked for or when auto finds one, else the CPU; `cuda` without a visible GPU is an InvalidArgument. threads > 0
// also sets torch's intra-op threads.
c10::Device PickDevice(const std::string& device, int threads, int index = 0);

}  // namespace train
}  // namespace d3flow
