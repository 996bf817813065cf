// OracleUpdateOperator: cached ground-truth targets per edge, mask-weighted like the network's.
#include "core/slam/oracle.h"

#include <torch/torch.h>

#include "common/error.h"
#include "core/ba/dba.h"
#include "core/geometry/projective.h"
#include "core/slam/frame_buffer.h"

namespace d3flow {
namespace slam {

void OracleOptions::Validate() const {
  D3FLOW_CHECK_OPTION(std::isfinite(confidence_logit), "OracleOptions", "confidence_logit",
                      std::to_string(confidence_logit));
  D3FLOW_CHECK_OPTION(eta_mask >= 0, "OracleOptions", "eta_mask", std::to_string(eta_mask));
  D3FLOW_CHECK_OPTION(eta >= 0, "OracleOptions", "eta", std::to_string(eta));
}

OracleUpdateOperator::OracleUpdateOperator(std::shared_ptr<GroundTruthSource> source, const OracleOptions& options)
    : source_(std::move(source)), options_(options) {
  options_.Validate();
  if (!source_) throw InvalidArgument("OracleUpdateOperator: no ground-truth source");
  if (options_.use_gt_mask && !source_->has_dynamic_mask())
    throw InvalidArgument(OptionError("OracleOptions", "use_gt_mask", "true",
                                      "the ground-truth source has dynamic masks"));
}

EncodedFrame OracleUpdateOperator::Encode(const FrameInput& f) {
  EncodedFrame e;
  e.index = f.index;
  return e;
}

void OracleUpdateOperator::Store(const EncodedFrame&, FrameBuffer&, int64_t) {}

double OracleUpdateOperator::MotionMagnitude(const FrameBuffer& buffer, int64_t ref_slot, const EncodedFrame& e) {
  const int64_t h = buffer.ht(), w = buffer.wd();
  auto c = source_->Correspondences(buffer.frame_index[size_t(ref_slot)], e.index, false, h, w);
  auto grid = geo::CoordsGrid(h, w, c.options());
  auto v = c.select(-1, 2);
  auto mag = (c.slice(-1, 0, 2) - grid).norm(2, -1);
  const double n = v.sum().item<double>();
  // A frame that shares nothing with the keyframe has moved "infinitely" far.
  return n > 0 ? (mag * v).sum().item<double>() / n : 1e3;
}

EdgeState OracleUpdateOperator::InitEdges(const FrameBuffer& buffer, const at::Tensor& ii, const at::Tensor& jj,
                                          EdgeCorr /*corr*/) {
  const int64_t e = ii.size(0), h = buffer.ht(), w = buffer.wd();
  auto corr = at::zeros({e, h, w, 3});
  auto mask = at::ones({e, h, w});
  for (int64_t k = 0; k < e; ++k) {
    const int64_t i = ii[k].item<int64_t>(), j = jj[k].item<int64_t>();
    const int64_t fi = buffer.frame_index[size_t(i)], fj = buffer.frame_index[size_t(j)];
    corr[k].copy_(source_->Correspondences(fi, fj, i == j, h, w));
    if (options_.use_gt_mask) mask[k].copy_(source_->DynamicMask(fi, h, w));
  }
  const auto dev = buffer.options().device();
  return {corr.to(dev), mask.to(dev)};
}

UpdateResult OracleUpdateOperator::Update(const FrameBuffer& buffer, const at::Tensor&, const at::Tensor&,
                                          const at::Tensor&, const at::Tensor&, EdgeState& state) {
  UpdateResult r;
  const auto& corr = state.at(0);
  const auto& mask = state.at(1);
  r.target = corr.slice(-1, 0, 2).clone();
  auto m2 = mask.unsqueeze(-1).expand({-1, -1, -1, 2});
  auto logits = at::full_like(m2, options_.confidence_logit);
  r.weight = ba::MaskedWeight(logits, m2, options_.eta_mask) * corr.slice(-1, 2, 3);
  r.eta = at::full({buffer.capacity(), buffer.ht(), buffer.wd()}, options_.eta, buffer.options());
  r.mask = mask.clone();
  return r;
}

}  // namespace slam
}  // namespace d3flow
