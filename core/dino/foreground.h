// The DINO foreground prior (paper §3.4 "DINO Mask Guidance", after Amir et al. 2021 "Deep ViT Features as
// Dense Visual Descriptors"): last-block attention keys of DINO ViT-S/8 are clustered with k-means over the
// frames of a sequence; a cluster is foreground when its patches are salient (mean CLS attention, min-max
// normalised per frame, above a threshold) in enough of the frames it appears in; the patch decision is
// upsampled to the image. Output convention (docs/architecture.md §3): 1 = static background, 0 = foreground.
// Differences to Amir et al.'s co-segmentation: no log-binning of descriptors, no GrabCut refinement; the
// online mode clusters a sliding window of frames (the prior interface hands frames one at a time).
#pragma once

#include <deque>
#include <string>

#include <ATen/core/Tensor.h>
#include <c10/core/Device.h>

#include "core/dino/kmeans.h"
#include "core/dino/vit.h"

namespace d3flow {
namespace dino {

struct DinoMaskOptions {
  int input_width = 0, input_height = 0;  // ViT input size in px (0 = the frame's size)
  int stride = 0;                         // patch stride (0 = patch size; 4 for Amir et al.'s ViT-S/8 setting)
  int num_clusters = 10;
  int kmeans_iters = 30;
  uint64_t seed = 0;
  double saliency_threshold = 0.065;  // on min-max normalised CLS attention (0..1)
  double vote_fraction = 0.75;        // salient in >= this fraction of the frames a cluster appears in
  double max_foreground_fraction = 0.6;  // least salient foreground clusters are dropped above this share of
                                         // patches (an all-foreground prior would leave L_geo no pixels)
  int window_frames = 8;              // online mode: frames whose descriptors are clustered together
  int max_fit_descriptors = 40000;    // k-means is fitted on at most this many (evenly strided) descriptors
  bool bilinear = true;               // upsampling of the patch decision: bilinear + 0.5 threshold, or nearest
  int batch_size = 8;                 // frames per ViT forward
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

// labels: [F,N] int64 cluster per patch, saliency: [F,N] float in [0,1] -> [K] bool, true = foreground cluster.
// When the chosen clusters hold more than max_fraction of all patches, the least salient ones (by mean saliency
// over all frames) are dropped until they do not.
at::Tensor SelectForegroundClusters(const at::Tensor& labels, const at::Tensor& saliency, int64_t k,
                                    double saliency_threshold, double vote_fraction, double max_fraction = 1.0);

// fg: [B,gh,gw] float (1 = foreground patch), patch cell (i, j) of an in_w x in_h ViT input centred at pixel
// (j*stride + patch/2 - 0.5, i*stride + patch/2 - 0.5); the output grid out_w x out_h covers the same image.
// Returns uint8 [B,out_h,out_w] prior masks, 1 = static background, 0 = foreground (device of fg).
at::Tensor PatchMaskToPrior(const at::Tensor& fg, int patch, int stride, int in_h, int in_w, int out_h, int out_w,
                            bool bilinear);

class DinoForeground {
 public:
  // Throws InvalidArgument from options.Validate(). The model is moved to `device` and put in eval mode.
  DinoForeground(DinoVit model, const DinoMaskOptions& options, c10::Device device);

  struct Features {
    at::Tensor keys;      // [B,N,D] float32, L2-normalised per patch, on the device
    at::Tensor saliency;  // [B,N] float32 in [0,1]: head-mean CLS attention, min-max normalised per frame
    int grid_h = 0, grid_w = 0, in_h = 0, in_w = 0;
  };
  // rgb: [B,H,W,3] uint8 RGB, any device; processed in batches of options.batch_size on the device.
  Features Extract(const at::Tensor& rgb);

  // Batch mode: one k-means over all frames. rgb [B,H,W,3] uint8 -> [B,out_h,out_w] uint8 (CPU).
  at::Tensor SegmentFrames(const at::Tensor& rgb, int out_h, int out_w);
  // Online mode: clusters this frame with the previous window_frames - 1 frames (centroids warm-started from the
  // previous call). rgb [H,W,3] uint8 -> [out_h,out_w] uint8 (CPU). Call Reset() between sequences.
  at::Tensor AddFrame(const at::Tensor& rgb, int out_h, int out_w);
  void Reset();

  const DinoMaskOptions& options() const { return opt_; }
  c10::Device device() const { return device_; }
  DinoVit& model() { return model_; }

 private:
  at::Tensor FitDescriptors(const at::Tensor& keys) const;  // [F*N,D] strided subset
  DinoVit model_;
  DinoMaskOptions opt_;
  c10::Device device_;
  std::deque<Features> window_;
  at::Tensor centroids_;
};

// "auto" (CUDA when available, else CPU), "cpu", "cuda", "cuda:1". InvalidArgument otherwise or when CUDA is
// asked for and absent.
c10::Device ParseDevice(const std::string& s);

}  // namespace dino
}  // namespace d3flow
