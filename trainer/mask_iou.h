// `d3flow mask-iou`: how well the network's dynamic mask M_d finds the moving objects of real videos with object
// masks (issue 16 item 5: DAVIS). For clips spread over every sequence of a shard that carries gt/dynamic_mask
// (e.g. `prepare images DAVIS/JPEGImages/480p` with the DAVIS annotations beside it), one forward of the model
// (inference: no optimiser step, augmentation off) from the weights; M_d of every edge's source frame after the
// last update iteration, predicted dynamic where M_d < 0.5, against the object mask of that frame.
// The clips are loaded without ground truth (the training loader); the masks are read through
// ShardReader::OpenGroundTruth for the measurement only, cropped as the loader crops (centre) -- checked on the
// images themselves.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "trainer/data.h"
#include "trainer/model.h"

namespace d3flow {
namespace train {

struct MaskIouOptions {
  std::string shard;
  std::string weights;               // training or network checkpoint (InitModel); empty: random (tests)
  ModelOptions model;
  ClipOptions clip;                  // frames, crop (default: the shard's size rounded down to a multiple of 8)
  int clips_per_sequence = 2;        // spread over each sequence's clip starts
  std::string device = "auto";       // auto | cpu | cuda
  int threads = 0;
  bool progress = true;
  void Validate() const;             // InvalidArgument naming the field
};

struct MaskIouSequence {
  std::string name;
  int clips = 0;
  double iou = 0;                 // mean over the clips that have GT dynamic pixels
  double predicted_fraction = 0;  // share of pixels with M_d < 0.5
  double gt_fraction = 0;         // share of GT dynamic pixels
};

struct MaskIouResult {
  std::vector<MaskIouSequence> sequences;
  double mean_iou = 0;            // mean over sequences (each sequence counts once)
  double pooled_iou = 0;          // intersection / union summed over every clip
  std::string device;
  int64_t gt_reads_by_loader = 0; // OpenGroundTruth calls by the clip loader (must be 0)
};

// IoU of two boolean masks of one shape: |a & b| / |a | b|; NaN when both are empty.
double MaskIoU(const at::Tensor& predicted_dynamic, const at::Tensor& gt_dynamic);

MaskIouResult RunMaskIou(const MaskIouOptions& options);
// The same with a given model (on options.device; tests inject one whose mask is known). options.weights unused.
MaskIouResult RunMaskIou(const MaskIouOptions& options, Model* model);

}  // namespace train
}  // namespace d3flow
