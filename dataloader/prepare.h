// prepare: dataset folder -> HDF5 shard. Per sequence: decode, resize, prior masks, pair selection with epipolar
// init poses, ground truth under gt/. Parallel over sequences; the shard appears only when complete.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

#include "dataloader/pairs.h"
#include "dataloader/synth_io.h"

namespace d3flow {
namespace data {

struct PrepareOptions {
  DatasetKind kind = DatasetKind::kTartanAir;
  std::string input;    // a sequence folder or a folder holding several
  std::string output;   // shard path (.h5)
  std::string prior = "object";
  int width = 0, height = 0;  // --resize WxH; 0 = keep the source size
  PairSelectionOptions pairs;  // window, flow_lo, flow_hi, ...
  int jobs = 0;                // worker threads over sequences; 0 = hardware concurrency
  bool write_ground_truth = true;
  int deflate_level = 3;
  std::string image_codec = "raw";  // "raw" (format version 1) | "jpeg" (version 2)
  int jpeg_quality = 90;
  bool gt_half = false;        // gt/depth and gt/flow as float16 (ShardWriterOptions::gt_half)
  bool progress = true;        // progress bar on stderr
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

struct PrepareStats {
  int sequences = 0;
  int64_t frames = 0;
  int64_t pairs = 0;
  double seconds = 0;
  double frames_per_second = 0;
};

// Runs the pipeline. Errors (IoError / InvalidArgument naming the file and the reason) leave no shard behind.
// `stop` (optional) aborts between frames (InvalidArgument "stopped").
PrepareStats RunPrepare(const PrepareOptions& options, const std::atomic<bool>* stop = nullptr);

// Parses "WxH" (e.g. "320x240"); InvalidArgument naming `field` otherwise.
void ParseResize(const std::string& s, const std::string& field, int* w, int* h);

}  // namespace data
}  // namespace d3flow
