// Writes a SynthScene to disk in TartanAir's layout (static scenes) or PointOdyssey's (dynamic scenes), plus
// our extra ground truth (flow, dynamic masks, metadata). Layouts and extra files: docs/data.md.
#pragma once

#include <functional>
#include <string>

#include "dataloader/readers.h"
#include "dataloader/synth.h"

namespace d3flow {
namespace data {

struct SynthWriteOptions {
  DatasetKind layout = DatasetKind::kTartanAir;
  bool png_rgb = false;  // PointOdyssey: rgbs/rgb_%05d.png instead of .jpg (lossless)
  int jpeg_quality = 95;
  std::function<void(int done, int total)> progress;  // called after each frame (from the calling thread)
};

// Renders every frame and writes it under `dir` (created). Throws IoError naming the file on failure.
void WriteSynthDataset(const SynthScene& scene, const std::string& dir, const SynthWriteOptions& options);

}  // namespace data
}  // namespace d3flow
