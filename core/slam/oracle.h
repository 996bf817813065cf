// The ORACLE update operator: ground-truth correspondences (and optionally ground-truth dynamic masks) in place of
// the network, for tests of the SLAM machinery and for upper bounds. It sees ground truth only through a
// GroundTruthSource, implemented by the evaluator (evaluator/oracle_source.h) from a dataset's GT streams; the
// self-supervised training path (trainer/, core/losses) neither links the evaluator nor constructs this class.
//
// Targets: for the source pixel (8x, 8y) of frame i the true position in frame j (true optical flow, so points
// on moving objects land where they really go), divided by 8; invalid (out of view / no GT) pixels get weight 0.
// Weights: w_d = sigmoid(confidence_logit - (1 - M_d) eta_mask) with M_d = the GT mask (use_gt_mask) or 1 (then
// dynamic pixels pull the BA like static ones -- the "no mask" ablation). Damping: a constant eta.
#pragma once

#include <cstdint>
#include <memory>

#include "core/slam/update_operator.h"

namespace d3flow {
namespace slam {

class GroundTruthSource {
 public:
  virtual ~GroundTruthSource() = default;
  // Correspondences of frame i's grid pixels (8x, 8y), x < w, y < h, in frame j -- or, with right = true (j == i),
  // in frame i's right image. Returns [h, w, 3] float32 CPU: (column, row) in 1/8-resolution pixels, valid (0/1).
  virtual at::Tensor Correspondences(int64_t i, int64_t j, bool right, int64_t h, int64_t w) = 0;
  virtual bool has_dynamic_mask() const = 0;
  // [h, w] float32 CPU, 1 = static, 0 = dynamic, sampled at (8x, 8y).
  virtual at::Tensor DynamicMask(int64_t i, int64_t h, int64_t w) = 0;
};

struct OracleOptions {
  bool use_gt_mask = true;         // weight by the GT dynamic mask (needs source->has_dynamic_mask())
  double confidence_logit = 4.0;   // w of every valid pixel (sigmoid(4) = 0.98)
  double eta_mask = 10.0;          // eta in w_d, >= 0 (paper: 10)
  double eta = 1e-3;               // DBA depth damping, >= 0
  // Throws InvalidArgument naming the field.
  void Validate() const;
};

class OracleUpdateOperator : public UpdateOperator {
 public:
  OracleUpdateOperator(std::shared_ptr<GroundTruthSource> source, const OracleOptions& options);
  std::string name() const override { return options_.use_gt_mask ? "oracle (GT flow + GT mask)" : "oracle (GT flow)"; }

  EncodedFrame Encode(const FrameInput& f) override;
  void Store(const EncodedFrame& e, FrameBuffer& buffer, int64_t slot) override;
  double MotionMagnitude(const FrameBuffer& buffer, int64_t ref_slot, const EncodedFrame& e) override;
  // corr is ignored (no correlation: the targets are cached per edge either way).
  EdgeState InitEdges(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                      EdgeCorr corr) override;
  UpdateResult Update(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj, const at::Tensor& coords1,
                      const at::Tensor& prev_target, EdgeState& state) override;

 private:
  std::shared_ptr<GroundTruthSource> source_;
  OracleOptions options_;
};

}  // namespace slam
}  // namespace d3flow
