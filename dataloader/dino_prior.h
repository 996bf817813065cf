// The "dino" prior-mask provider: DINO ViT foreground clustering (core/dino) behind priors.h's registry, so
// `d3flow prepare --prior dino --dino-weights <file>` writes DINO masks (1 = static background, 0 = foreground).
#pragma once

#include <string>

#include "core/dino/foreground.h"

namespace d3flow {
namespace data {

struct DinoPriorOptions {
  std::string weights;          // official DINO state dict (torch.save zip); "" = $D3FLOW_DINO_WEIGHTS
  std::string device = "auto";  // auto | cpu | cuda[:N]
  std::string checkpoint_key;   // for training checkpoints ("teacher"); "" = auto
  dino::DinoMaskOptions mask;   // clustering; online mode (window of mask.window_frames frames)
  // Throws InvalidArgument naming the field (weights missing, bad device, bad mask options).
  void Validate() const;
};

// Registers kind "dino" with these options (replacing an earlier registration). The checkpoint is read once, on
// the first Compute(), and shared by every provider made afterwards. MakePriorProvider("dino") then throws
// InvalidArgument when no weights path is known and IoError when the file cannot be read.
void RegisterDinoPrior(const DinoPriorOptions& options = {});

// The weights path actually used: options.weights, else $D3FLOW_DINO_WEIGHTS, else "".
std::string ResolveDinoWeights(const DinoPriorOptions& options);

}  // namespace data
}  // namespace d3flow
