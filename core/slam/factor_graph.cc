// FactorGraph: edges, proximity selection with NMS, inactive factors, keyframe removal, and the windowed DBA.
#include "core/slam/factor_graph.h"
#include "core/slam/profile.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <set>
#include <tuple>
#include <unordered_map>
#include <utility>

#include <torch/torch.h>

#include "core/ba/dba.h"
#include "core/ba/induced_coords.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "core/ops/device_memory.h"

namespace d3flow {
namespace slam {

namespace {

at::Tensor ToTensor(const std::vector<int64_t>& v) {
  return torch::tensor(v.empty() ? std::vector<int64_t>{} : v, torch::kLong).view({int64_t(v.size())});
}

// ii and jj in one host-to-device copy (pinned, no host synchronisation on a GPU): [ii; jj] on `dev`, *ti and *tj
// its two halves (contiguous views).
void PairToDevice(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj, const c10::Device& dev,
                  at::Tensor* ti, at::Tensor* tj) {
  std::vector<int64_t> both(ii);
  both.insert(both.end(), jj.begin(), jj.end());
  auto t = ops::HostToDevice(ToTensor(both), dev);
  const int64_t e = int64_t(ii.size());
  *ti = t.slice(0, 0, e);
  *tj = t.slice(0, e, e + int64_t(jj.size()));
}

// SE3 [7] of a pure translation (x, 0, 0) on the given options.
at::Tensor TranslationX(double x, const c10::TensorOptions& o) {
  return torch::tensor({x, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0}, o.dtype(at::kFloat));
}

// Rows of a [E, ...] tensor (undefined or empty-safe).
at::Tensor Rows(const at::Tensor& t, const std::vector<int64_t>& idx) {
  return t.index_select(0, ops::HostToDevice(ToTensor(idx), t.device()));
}

// Rows `idx` of two [E, ...] tensors (target and weight), the index copied once when they share a device.
std::pair<at::Tensor, at::Tensor> Rows2(const at::Tensor& a, const at::Tensor& b, const std::vector<int64_t>& idx) {
  if (a.device() != b.device()) return {Rows(a, idx), Rows(b, idx)};
  const auto t = ops::HostToDevice(ToTensor(idx), a.device());
  return {a.index_select(0, t), b.index_select(0, t)};
}

at::Tensor CatRows(const at::Tensor& a, const at::Tensor& b) {
  if (!a.defined() || a.size(0) == 0) return b;
  if (!b.defined() || b.size(0) == 0) return a;
  return at::cat({a, b}, 0);
}

// The fused induced-coordinates kernel (core/ba/induced_coords.h) replaces geo::ProjectiveTransform on the frame
// buffer's tensors when they are CUDA float32/float64, nothing asks for their gradient (the SLAM runs under
// NoGradGuard; training goes through core/ba's DBA, never FactorGraph), the build has the kernel and
// GraphConfig::fused_projection is on. CPU: always geo::ProjectiveTransform, unchanged.
bool UseFusedProjection(const FrameBuffer& b, const GraphConfig& cfg) {
  if (!cfg.fused_projection || !ba::HaveInducedCoordsKernel() || !b.disps.is_cuda()) return false;
  const auto dt = b.disps.scalar_type();
  if ((dt != at::kFloat && dt != at::kDouble) || b.poses.scalar_type() != dt || b.intrinsics.scalar_type() != dt ||
      !b.poses.is_cuda() || !b.intrinsics.is_cuda())
    return false;
  return !(at::GradMode::is_enabled() &&
           (b.poses.requires_grad() || b.disps.requires_grad() || b.intrinsics.requires_grad()));
}

}  // namespace

EdgeState SelectEdges(const EdgeState& s, const at::Tensor& idx) {
  EdgeState out;
  std::unordered_map<c10::Device, at::Tensor> on;  // one copy of the index per device
  for (const auto& t : s) {
    if (!t.defined()) {
      out.push_back(t);
      continue;
    }
    auto it = on.find(t.device());
    if (it == on.end()) it = on.emplace(t.device(), ops::HostToDevice(idx, t.device())).first;
    out.push_back(t.index_select(0, it->second));
  }
  return out;
}

EdgeState ConcatEdges(const EdgeState& a, const EdgeState& b) {
  if (a.empty()) return b;
  if (b.empty()) return a;
  TORCH_CHECK(a.size() == b.size(), "ConcatEdges: states of different operators");
  EdgeState out;
  for (size_t k = 0; k < a.size(); ++k) out.push_back(CatRows(a[k], b[k]));
  return out;
}

FactorGraph::FactorGraph(FrameBuffer* buffer, UpdateOperator* op, const GraphConfig& cfg)
    : buf_(buffer), op_(op), cfg_(cfg) {
  eta_ = at::zeros({buf_->capacity(), buf_->ht(), buf_->wd()}, buf_->options());
  if (cfg_.ba_graphs) ba_graphs_ = std::make_unique<ba::StepGraphCache>();
}

void FactorGraph::DropIndexCaches() {
  pass_index_.clear();
  ba_index_ = BaIndex();
  inactive_rows_ = InactiveRows();
}

void FactorGraph::Clear() {
  ii_.clear();
  jj_.clear();
  age_.clear();
  state_.clear();
  target_ = at::Tensor();
  weight_ = at::Tensor();
  ii_inac_.clear();
  jj_inac_.clear();
  target_inac_ = at::Tensor();
  weight_inac_ = at::Tensor();
}

at::Tensor FactorGraph::InducedCoords(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj,
                                      at::Tensor* valid) const {
  const int64_t e = int64_t(ii.size()), h = buf_->ht(), w = buf_->wd();
  if (e == 0) {
    if (valid) *valid = at::zeros({0, h, w}, buf_->options());
    return at::zeros({0, h, w, 2}, buf_->options());
  }
  at::Tensor ti, tj;
  PairToDevice(ii, jj, buf_->options().device(), &ti, &tj);
  return InducedCoordsOn(ii, jj, ti, tj, valid);
}

// ti, tj: ii, jj on the buffer's device (e > 0).
at::Tensor FactorGraph::InducedCoordsOn(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj,
                                        const at::Tensor& ti, const at::Tensor& tj, at::Tensor* valid) const {
  const int64_t e = int64_t(ii.size()), h = buf_->ht(), w = buf_->wd();
  const auto dev = buf_->options().device();
  if (UseFusedProjection(*buf_, cfg_)) {
    // One kernel launch; stereo edges (i, i) map into the right camera TranslationX(-baseline) * T_i as below.
    ba::InducedOptions o;
    o.stereo_self_edges = true;
    o.stereo_tx = -cfg_.baseline;
    return ba::InducedCoordsCuda(buf_->poses, buf_->disps, buf_->intrinsics, ti, tj, o, valid);
  }
  // Two frames per edge: (source pose, target pose) with the target replaced by the right camera for stereo.
  auto Pi = buf_->poses.index_select(0, ti);
  auto Pj = buf_->poses.index_select(0, tj);
  std::vector<int64_t> stereo;
  for (int64_t k = 0; k < e; ++k)
    if (ii[size_t(k)] == jj[size_t(k)]) stereo.push_back(k);
  if (!stereo.empty()) {
    auto s = ops::HostToDevice(ToTensor(stereo), dev);
    auto Tr = TranslationX(-cfg_.baseline, buf_->options()).to(dev);
    Pj.index_copy_(0, s, geo::Mul(geo::Group::kSE3, Tr.expand({int64_t(stereo.size()), 7}), Pi.index_select(0, s)));
  }
  auto poses = at::stack({Pi, Pj}, 1).view({1, 2 * e, 7});
  auto disps = buf_->disps.index_select(0, ti).unsqueeze(1).expand({e, 2, h, w}).reshape({1, 2 * e, h, w});
  auto intr = buf_->intrinsics.index_select(0, ti).unsqueeze(1).expand({e, 2, 4}).reshape({1, 2 * e, 4});
  auto li = at::arange(0, 2 * e, 2, at::TensorOptions().dtype(at::kLong).device(dev));
  auto r = geo::ProjectiveTransform(poses, disps, intr, li, li + 1, false);
  if (valid) *valid = r.valid[0].squeeze(-1);
  return r.coords[0];
}

std::vector<double> FactorGraph::Distance(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj,
                                          double beta, bool bidirectional) const {
  if (!bidirectional) return DistanceOneWay(ii, jj, beta);
  // Both directions in one batch (one pass of the projective transform and one device-to-host copy instead of
  // two): the edges are independent, so the numbers are those of two separate calls.
  std::vector<int64_t> a(ii), b(jj);
  a.insert(a.end(), jj.begin(), jj.end());
  b.insert(b.end(), ii.begin(), ii.end());
  const auto both = DistanceOneWay(a, b, beta);
  const size_t e = ii.size();
  std::vector<double> out(e);
  for (size_t k = 0; k < e; ++k) out[k] = 0.5 * (both[k] + both[e + k]);
  return out;
}

std::vector<double> FactorGraph::DistanceOneWay(const std::vector<int64_t>& ii, const std::vector<int64_t>& jj,
                                                double beta) const {
  const int64_t e = int64_t(ii.size()), h = buf_->ht(), w = buf_->wd();
  std::vector<double> out(size_t(e), 0.0);
  const auto dev = buf_->options().device();
  const int64_t chunk = 512;
  const bool fused = UseFusedProjection(*buf_, cfg_);
  for (int64_t a = 0; a < e; a += chunk) {
    const int64_t b = std::min(e, a + chunk), m = b - a;
    std::vector<int64_t> si(ii.begin() + a, ii.begin() + b), sj(jj.begin() + a, jj.begin() + b);
    at::Tensor ti, tj;
    PairToDevice(si, sj, dev, &ti, &tj);
    at::Tensor cf, vf, ct, vt;  // full and translation-only flow: coords [m, h, w, 2], valid [m, h, w]
    if (fused) {
      ba::InducedOptions o;  // (i, i) is the identity here, as in the stacked layout below
      cf = ba::InducedCoordsCuda(buf_->poses, buf_->disps, buf_->intrinsics, ti, tj, o, &vf);
      o.translation_only = true;
      ct = ba::InducedCoordsCuda(buf_->poses, buf_->disps, buf_->intrinsics, ti, tj, o, &vt);
    } else {
      auto G = geo::RelativePoses(buf_->poses.unsqueeze(0), ti, tj)[0];  // [m, 7] T_j T_i^-1
      auto Gt = G.clone();
      Gt.slice(1, 3, 7).zero_();
      Gt.select(1, 6).fill_(1.0);
      auto id = at::zeros_like(G);
      id.select(1, 6).fill_(1.0);
      // Frames per edge: identity (source), full relative pose, translation-only relative pose.
      auto poses = at::stack({id, G, Gt}, 1).view({1, 3 * m, 7});
      auto disps = buf_->disps.index_select(0, ti).unsqueeze(1).expand({m, 3, h, w}).reshape({1, 3 * m, h, w});
      auto intr = buf_->intrinsics.index_select(0, ti).unsqueeze(1).expand({m, 3, 4}).reshape({1, 3 * m, 4});
      auto src = at::arange(0, 3 * m, 3, at::TensorOptions().dtype(at::kLong).device(dev));
      auto rf = geo::ProjectiveTransform(poses, disps, intr, src, src + 1, false);
      auto rt = geo::ProjectiveTransform(poses, disps, intr, src, src + 2, false);
      cf = rf.coords[0], vf = rf.valid[0].squeeze(-1);
      ct = rt.coords[0], vt = rt.valid[0].squeeze(-1);
    }
    if (!grid_.defined()) grid_ = geo::CoordsGrid(h, w, buf_->options());  // once per graph, never written
    const auto& grid = grid_;
    auto ff = (cf - grid).norm(2, -1);  // [m, h, w]
    auto ft = (ct - grid).norm(2, -1);
    auto valid = vf * vt;
    auto vs = valid.sum({1, 2});
    auto acc = ((beta * ff + (1 - beta) * ft) * valid).sum({1, 2});
    // The two sums to the host in one copy; the mean and its guards there, in the sums' dtype as the device ops
    // did them (where(vs > 0.75 h w, acc / max(vs, 1), 1000), NaN and +-inf to 1000; IEEE division either side).
    const auto sums = at::stack({acc, vs}).to(at::kCPU).contiguous();  // [2, m]
    auto finish = [&](auto zero) {
      using T = decltype(zero);
      const T* sa = sums.data_ptr<T>();
      const T* sv = sa + m;
      const T need = T(0.75 * double(h * w));
      for (int64_t k = 0; k < m; ++k) {
        T r = sv[k] > need ? sa[k] / std::max(sv[k], T(1)) : T(1000);
        if (!std::isfinite(r)) r = T(1000);
        out[size_t(a + k)] = double(r);
      }
    };
    if (sums.scalar_type() == at::kDouble) {
      finish(double());
    } else {
      TORCH_CHECK(sums.scalar_type() == at::kFloat, "FactorGraph::Distance: float32 or float64 buffers, got ",
                  sums.scalar_type());
      finish(float());
    }
  }
  return out;
}

void FactorGraph::AddFactors(std::vector<int64_t> ii, std::vector<int64_t> jj, bool remove) {
  std::set<std::pair<int64_t, int64_t>> have;
  for (size_t k = 0; k < ii_.size(); ++k) have.insert({ii_[k], jj_[k]});
  for (size_t k = 0; k < ii_inac_.size(); ++k) have.insert({ii_inac_[k], jj_inac_[k]});
  std::vector<int64_t> ni, nj;
  for (size_t k = 0; k < ii.size(); ++k) {
    if (ii[k] < 0 || jj[k] < 0 || ii[k] >= buf_->size() || jj[k] >= buf_->size()) continue;
    if (ii[k] == jj[k] && cfg_.mode != Mode::kStereo) continue;
    if (have.insert({ii[k], jj[k]}).second) {
      ni.push_back(ii[k]);
      nj.push_back(jj[k]);
    }
  }
  if (ni.empty()) return;
  if (cfg_.max_factors > 0 && remove && int64_t(ii_.size() + ni.size()) > cfg_.max_factors) {
    // Drop the oldest active edges to make room (store them as inactive, as DROID does).
    const int64_t excess = int64_t(ii_.size() + ni.size()) - cfg_.max_factors;
    std::vector<int64_t> order(ii_.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return age_[size_t(a)] > age_[size_t(b)]; });
    std::vector<bool> mask(ii_.size(), false);
    for (int64_t k = 0; k < std::min<int64_t>(excess, int64_t(order.size())); ++k) mask[size_t(order[size_t(k)])] = true;
    RemoveFactors(mask, true);
  }
  auto ti = ToTensor(ni), tj = ToTensor(nj);
  auto coords = InducedCoords(ni, nj);
  state_ = ConcatEdges(state_, op_->InitEdges(*buf_, ti, tj, cfg_.corr));
  peak_state_bytes_ = std::max(peak_state_bytes_, state_bytes());
  target_ = CatRows(target_, coords);
  weight_ = CatRows(weight_, at::zeros_like(coords));
  ii_.insert(ii_.end(), ni.begin(), ni.end());
  jj_.insert(jj_.end(), nj.begin(), nj.end());
  age_.insert(age_.end(), ni.size(), 0);
}

void FactorGraph::RemoveFactors(const std::vector<bool>& mask, bool store) {
  std::vector<int64_t> keep, drop;
  for (size_t k = 0; k < ii_.size(); ++k) (mask[k] ? drop : keep).push_back(int64_t(k));
  if (drop.empty()) return;
  if (store) {
    for (int64_t k : drop) {
      ii_inac_.push_back(ii_[size_t(k)]);
      jj_inac_.push_back(jj_[size_t(k)]);
    }
    const auto dropped = Rows2(target_, weight_, drop);
    target_inac_ = CatRows(target_inac_, dropped.first);
    weight_inac_ = CatRows(weight_inac_, dropped.second);
  }
  auto tk = ToTensor(keep);
  state_ = SelectEdges(state_, tk);
  std::tie(target_, weight_) = Rows2(target_, weight_, keep);
  std::vector<int64_t> ni, nj, na;
  for (int64_t k : keep) {
    ni.push_back(ii_[size_t(k)]);
    nj.push_back(jj_[size_t(k)]);
    na.push_back(age_[size_t(k)]);
  }
  ii_ = ni;
  jj_ = nj;
  age_ = na;
}

void FactorGraph::RemoveOlderThan(int64_t max_age) {
  std::vector<bool> m(ii_.size());
  for (size_t k = 0; k < ii_.size(); ++k) m[k] = age_[k] > max_age;
  RemoveFactors(m, true);
}

void FactorGraph::RemoveSourcesBelow(int64_t slot, bool store) {
  std::vector<bool> m(ii_.size());
  for (size_t k = 0; k < ii_.size(); ++k) m[k] = ii_[k] < slot;
  RemoveFactors(m, store);
}

void FactorGraph::AddNeighborhood(int64_t t0, int64_t t1, int64_t r) {
  std::vector<int64_t> ii, jj;
  for (int64_t i = t0; i < t1; ++i)
    for (int64_t j = t0; j < t1; ++j)
      if (i != j && std::abs(i - j) <= r) {
        ii.push_back(i);
        jj.push_back(j);
      }
  if (cfg_.mode == Mode::kStereo)
    for (int64_t i = t0; i < t1; ++i) {
      ii.push_back(i);
      jj.push_back(i);
    }
  AddFactors(ii, jj, false);
}

void FactorGraph::AddProximity(int64_t t0, int64_t t1, int64_t rad, int64_t nms, double thresh, double beta,
                               bool remove) {
  D3FLOW_PROFILE("add_edges");
  const int64_t t = buf_->size();
  t0 = std::max<int64_t>(0, t0);
  t1 = std::max<int64_t>(0, t1);
  if (t0 >= t || t1 >= t) return;
  const int64_t ni = t - t0, nj = t - t1;
  std::vector<int64_t> pi, pj;
  for (int64_t i = t0; i < t; ++i)
    for (int64_t j = t1; j < t; ++j) {
      pi.push_back(i);
      pj.push_back(j);
    }
  const double inf = std::numeric_limits<double>::infinity();
  // Only pairs with j <= i - rad are scored (the nearer ones are added as temporal edges below).
  std::vector<int64_t> qi, qj, qk;
  for (size_t k = 0; k < pi.size(); ++k)
    if (!(pi[k] - rad < pj[k])) {
      qi.push_back(pi[k]);
      qj.push_back(pj[k]);
      qk.push_back(int64_t(k));
    }
  std::vector<double> d(pi.size(), inf);
  if (!qi.empty()) {
    auto dq = Distance(qi, qj, beta, false);
    for (size_t k = 0; k < qk.size(); ++k) d[size_t(qk[k])] = dq[k] > 100 ? inf : dq[k];
  }
  auto at_ = [&](int64_t i, int64_t j) -> double* {
    if (i < t0 || i >= t || j < t1 || j >= t) return nullptr;
    return &d[size_t((i - t0) * nj + (j - t1))];
  };
  auto suppress = [&](int64_t i, int64_t j) {
    for (int64_t di = -nms; di <= nms; ++di)
      for (int64_t dj = -nms; dj <= nms; ++dj)
        if (std::abs(di) + std::abs(dj) <= std::max<int64_t>(std::min<int64_t>(std::abs(i - j) - 2, nms), 0)) {
          if (double* p = at_(i + di, j + dj)) *p = inf;
        }
  };
  for (size_t k = 0; k < ii_.size(); ++k) suppress(ii_[k], jj_[k]);
  for (size_t k = 0; k < ii_inac_.size(); ++k) suppress(ii_inac_[k], jj_inac_[k]);
  std::vector<int64_t> ei, ej;
  for (int64_t i = t0; i < t; ++i) {
    if (cfg_.mode == Mode::kStereo) {
      ei.push_back(i);
      ej.push_back(i);
      if (double* p = at_(i, i)) *p = inf;
    }
    for (int64_t j = std::max<int64_t>(i - rad - 1, 0); j < i; ++j) {
      ei.push_back(i);
      ej.push_back(j);
      ei.push_back(j);
      ej.push_back(i);
      if (double* p = at_(i, j)) *p = inf;
    }
  }
  std::vector<size_t> ix(d.size());
  std::iota(ix.begin(), ix.end(), 0);
  std::stable_sort(ix.begin(), ix.end(), [&](size_t a, size_t b) { return d[a] < d[b]; });
  for (size_t k : ix) {
    if (!(d[k] <= thresh)) continue;  // also skips suppressed (inf) pairs
    if (cfg_.max_factors > 0 && int64_t(ei.size()) > cfg_.max_factors) break;
    const int64_t i = pi[k], j = pj[k];
    ei.push_back(i);
    ej.push_back(j);
    ei.push_back(j);
    ej.push_back(i);
    for (int64_t di = -nms; di <= nms; ++di)
      for (int64_t dj = -nms; dj <= nms; ++dj)
        if (std::abs(di) + std::abs(dj) <= std::max<int64_t>(std::min<int64_t>(std::abs(i - j) - 2, nms), 0)) {
          if (double* p = at_(i + di, j + dj)) *p = inf;
          if (double* p = at_(j + di, i + dj)) *p = inf;
        }
  }
  (void)ni;
  AddFactors(ei, ej, remove);
}

void FactorGraph::RemoveKeyframe(int64_t ix) {
  // Inactive factors touching ix go; later slots are renumbered.
  {
    std::vector<int64_t> keep;
    for (size_t k = 0; k < ii_inac_.size(); ++k)
      if (ii_inac_[k] != ix && jj_inac_[k] != ix) keep.push_back(int64_t(k));
    if (keep.size() != ii_inac_.size()) {
      std::vector<int64_t> a, b;
      for (int64_t k : keep) {
        a.push_back(ii_inac_[size_t(k)]);
        b.push_back(jj_inac_[size_t(k)]);
      }
      ii_inac_ = a;
      jj_inac_ = b;
      std::tie(target_inac_, weight_inac_) = Rows2(target_inac_, weight_inac_, keep);
    }
    for (auto& v : ii_inac_) v -= v > ix ? 1 : 0;
    for (auto& v : jj_inac_) v -= v > ix ? 1 : 0;
  }
  std::vector<bool> m(ii_.size());
  for (size_t k = 0; k < ii_.size(); ++k) m[k] = ii_[k] == ix || jj_[k] == ix;
  RemoveFactors(m, false);
  for (auto& v : ii_) v -= v > ix ? 1 : 0;
  for (auto& v : jj_) v -= v > ix ? 1 : 0;
  if (ix + 1 < buf_->capacity()) eta_.slice(0, ix, buf_->capacity() - 1).copy_(eta_.slice(0, ix + 1).clone());
  buf_->Remove(ix);
}

int64_t FactorGraph::state_bytes() const {
  int64_t n = 0;
  for (const auto& t : state_)
    if (t.defined()) n += int64_t(t.nbytes());
  return n;
}

const FactorGraph::PassIndex& FactorGraph::PassIndexFor(const std::vector<int64_t>& sel) {
  std::vector<int64_t> si, sj;
  for (int64_t k : sel) {
    si.push_back(ii_[size_t(k)]);
    sj.push_back(jj_[size_t(k)]);
  }
  // The last few edge sets (the frontend's one; UpdateLowMem's chunks, one per source range), most recent first.
  for (size_t k = 0; k < pass_index_.size(); ++k) {
    const PassIndex& c = pass_index_[k];
    if (c.sel == sel && c.si == si && c.sj == sj) {
      auto at = pass_index_.begin() + int64_t(k);
      std::rotate(pass_index_.begin(), at, at + 1);
      return pass_index_.front();
    }
  }
  constexpr size_t kKept = 8;
  if (pass_index_.size() >= kKept) pass_index_.pop_back();
  pass_index_.insert(pass_index_.begin(), PassIndex());
  PassIndex& px = pass_index_.front();
  const auto dev = buf_->options().device();
  px.sel = sel;
  px.tsel = ToTensor(sel);
  px.tsel_dev = ops::HostToDevice(px.tsel, dev);
  px.ti = ToTensor(si);
  px.tj = ToTensor(sj);
  if (!si.empty()) PairToDevice(si, sj, dev, &px.pi, &px.pj);
  // The sources in increasing order, each edge's position among them, and their edge counts.
  const std::set<int64_t> srcs(si.begin(), si.end());
  const std::vector<int64_t> src(srcs.begin(), srcs.end());
  std::vector<int64_t> local;
  std::vector<double> count(src.size(), 0.0);
  for (int64_t s : si) {
    const int64_t l = int64_t(std::lower_bound(src.begin(), src.end(), s) - src.begin());
    local.push_back(l);
    count[size_t(l)] += 1.0;
  }
  std::vector<int64_t> both(src);
  both.insert(both.end(), local.begin(), local.end());
  const auto t = ops::HostToDevice(ToTensor(both), dev);  // one copy for both lists
  px.src = t.slice(0, 0, int64_t(src.size()));
  px.src_local = t.slice(0, int64_t(src.size()));
  px.src_count = ops::HostToDevice(torch::tensor(count, torch::kDouble), dev)
                     .to(buf_->options().dtype())
                     .view({-1, 1, 1});
  px.si = std::move(si);
  px.sj = std::move(sj);
  return px;
}

void FactorGraph::OperatorPass(const std::vector<int64_t>& sel) {
  std::optional<profile::Scope> prep(std::in_place, "induced_coords");
  // The edge set's index tensors: made by the first pass over these edges, reused while they do not change.
  const PassIndex& px = PassIndexFor(sel);
  const std::vector<int64_t>& si = px.si;
  at::Tensor coords1;
  if (si.empty()) {
    coords1 = InducedCoords(si, px.sj);
  } else {
    coords1 = InducedCoordsOn(si, px.sj, px.pi, px.pj, nullptr);
  }
  // Over all edges in order (every frontend update) the operator gets the graph's state itself: no row copy of it
  // (with GraphConfig::corr = kVolume the volumes are hundreds of MB) and nothing to copy back. A subset (the
  // backend's chunks) gets its rows, and only the entries the operator replaced go back (UpdateOperator::Update:
  // changed entries are new tensors), so read-only ones (the volumes) are not copied either way.
  bool whole = sel.size() == ii_.size();
  for (size_t k = 0; whole && k < sel.size(); ++k) whole = sel[k] == int64_t(k);
  EdgeState rows = whole ? EdgeState() : SelectEdges(state_, px.tsel);
  EdgeState& st = whole ? state_ : rows;
  const EdgeState passed = rows;  // the selected rows' tensors (empty when whole)
  // The previous targets: over all edges the graph's own tensor (the operator only reads it; it is overwritten
  // below, after the operator has returned), else its rows.
  const at::Tensor prev = whole ? target_ : target_.index_select(0, px.tsel_dev);
  prep.reset();
  UpdateResult r = [&] {
    D3FLOW_PROFILE("operator");
    return op_->Update(*buf_, px.ti, px.tj, coords1, prev, st);
  }();
  D3FLOW_PROFILE("graph_bookkeeping");
  if (whole) {
    // All rows in order: a plain copy (the same values as index_copy_ over 0..E-1, converted alike).
    TORCH_CHECK(r.target.sizes() == target_.sizes() && r.weight.sizes() == weight_.sizes(),
                "FactorGraph: the operator's targets/weights are ", r.target.sizes(), " / ", r.weight.sizes(),
                ", the graph's ", target_.sizes());
    target_.copy_(r.target);
    weight_.copy_(r.weight);
  } else {
    target_.index_copy_(0, px.tsel_dev, r.target.to(target_.dtype()));
    weight_.index_copy_(0, px.tsel_dev, r.weight.to(weight_.dtype()));
    TORCH_CHECK(rows.size() == state_.size(), "FactorGraph: the operator changed the number of state tensors");
    for (size_t k = 0; k < state_.size(); ++k)
      if (state_[k].defined() && !rows[k].is_same(passed[k]))
        state_[k].index_copy_(0, ops::HostToDevice(px.tsel, state_[k].device()), rows[k]);
  }
  // Damping of the sources and the mean mask over each source's outgoing edges: the masks summed per source in
  // edge order (as an index_add_ over the buffer's slots would, row by row), divided by the source's edge count.
  if (si.empty()) return;
  eta_.index_copy_(0, px.src, r.eta.index_select(0, px.src));
  if (r.mask.defined()) {
    const auto mask = r.mask.scalar_type() == at::kFloat ? r.mask : r.mask.to(at::kFloat);
    auto acc = at::zeros({px.src.size(0), buf_->ht(), buf_->wd()}, buf_->options()).index_add_(0, px.src_local, mask);
    buf_->masks.index_copy_(0, px.src, acc.div_(px.src_count));
  }
}

void FactorGraph::Update(int64_t t0, int64_t t1, bool use_inactive, bool motion_only, double lm, double ep,
                         int64_t ba_steps) {
  if (ii_.empty()) return;
  D3FLOW_PROFILE("update");
  std::vector<int64_t> all(ii_.size());
  std::iota(all.begin(), all.end(), 0);
  OperatorPass(all);
  if (t0 < 0) t0 = std::max<int64_t>(1, *std::min_element(ii_.begin(), ii_.end()) + 1);
  if (t1 < 0) t1 = buf_->size();
  std::vector<int64_t> bi = ii_, bj = jj_;
  at::Tensor target = target_, weight = weight_;
  if (use_inactive && !ii_inac_.empty()) {
    std::vector<int64_t> sel;
    for (size_t k = 0; k < ii_inac_.size(); ++k)
      if (ii_inac_[k] >= t0 - 3 && jj_inac_[k] >= t0 - 3) sel.push_back(int64_t(k));
    if (!sel.empty()) {
      std::vector<int64_t> a, b;
      for (int64_t k : sel) {
        a.push_back(ii_inac_[size_t(k)]);
        b.push_back(jj_inac_[size_t(k)]);
      }
      bi.insert(bi.begin(), a.begin(), a.end());
      bj.insert(bj.begin(), b.begin(), b.end());
      // The selected inactive rows, kept while the selection and the inactive tensors (replaced, never written in
      // place, by every change of the inactive edges) are the same.
      InactiveRows& ir = inactive_rows_;
      if (!(ir.target.defined() && ir.sel == sel && ir.of_target.is_same(target_inac_) &&
            ir.of_weight.is_same(weight_inac_))) {
        ir.sel = sel;
        ir.of_target = target_inac_;
        ir.of_weight = weight_inac_;
        std::tie(ir.target, ir.weight) = Rows2(target_inac_, weight_inac_, sel);
      }
      target = at::cat({ir.target, target}, 0);
      weight = at::cat({ir.weight, weight}, 0);
    }
  }
  Ba(target, weight, bi, bj, t0, t1, motion_only, lm, ep, ba_steps);
  for (auto& a : age_) ++a;
}

void FactorGraph::UpdateLowMem(int64_t steps, int64_t chunk, double lm, double ep, int64_t ba_steps) {
  if (ii_.empty()) return;
  const int64_t n = buf_->size();
  for (int64_t s = 0; s < steps; ++s) {
    for (int64_t a = 0; a < n; a += chunk) {
      std::vector<int64_t> sel;
      for (size_t k = 0; k < ii_.size(); ++k)
        if (ii_[k] >= a && ii_[k] < a + chunk) sel.push_back(int64_t(k));
      if (!sel.empty()) OperatorPass(sel);
    }
    Ba(target_, weight_, ii_, jj_, 1, n, false, lm, ep, ba_steps);
    for (auto& a : age_) ++a;
  }
}

void FactorGraph::Ba(const at::Tensor& target, const at::Tensor& weight, const std::vector<int64_t>& ii,
                     const std::vector<int64_t>& jj, int64_t t0, int64_t t1, bool motion_only, double lm,
                     double ep, int64_t steps) {
  D3FLOW_PROFILE("dba");
  // Three parts, so that a profile names which one a host sync is in: the host-side edge and prior layout
  // ("setup"), the BA steps ("steps") and the write-back into the buffer ("write").
  std::optional<profile::Scope> part;
  part.emplace("setup");
  const auto o = buf_->options();
  const auto dev = o.device();
  const int64_t h = buf_->ht(), w = buf_->wd();
  // Edges inside [.., t1).
  std::vector<int64_t> keep;
  int64_t lo = std::numeric_limits<int64_t>::max();
  for (size_t k = 0; k < ii.size(); ++k)
    if (ii[k] < t1 && jj[k] < t1) {
      keep.push_back(int64_t(k));
      lo = std::min({lo, ii[k], jj[k]});
    }
  if (keep.empty() || lo >= t1) return;
  const int64_t nf = t1 - lo;
  // Virtual frames: stereo partners of the sources of (i, i) edges, then the RGB-D prior frames.
  std::vector<int64_t> vslot;    // keyframe slot the virtual frame is tied to
  std::vector<double> vbase;     // x baseline of the tie
  std::vector<int64_t> ei, ej;   // local edges
  std::vector<int64_t> stereo_v(size_t(nf), -1);
  // Stereo edges and the depth prior both become per-pixel inverse-depth priors realised through a virtual
  // frame at a large baseline kPriorBaseline: the prior's pull on the pose of the tied keyframe then scales with
  // (d / kPriorBaseline)^2 (negligible), while its depth information is exact (rectified stereo: the x residual
  // is linear in d, x_r = x - f b d; the y residual carries no depth information and is dropped).
  const double kPriorBaseline = 100.0;
  for (int64_t k : keep) {
    const int64_t i = ii[size_t(k)], j = jj[size_t(k)];
    if (i == j) {
      if (stereo_v[size_t(i - lo)] < 0) {
        stereo_v[size_t(i - lo)] = int64_t(vslot.size());
        vslot.push_back(i);
        vbase.push_back(kPriorBaseline);
      }
    }
  }
  std::vector<int64_t> prior_slots;
  if (cfg_.mode == Mode::kRgbd && !motion_only) {
    auto has = (buf_->disps_sens.slice(0, lo, t1) > 0).any(2).any(1).to(at::kCPU);
    for (int64_t s = std::max(lo, t0); s < t1; ++s)
      if (has[s - lo].item<bool>()) {
        prior_slots.push_back(s);
        vslot.push_back(s);
        vbase.push_back(kPriorBaseline);
      }
  }
  const int64_t nv = int64_t(vslot.size());
  // The index tensors below depend on the edges, the window and the prior slots only: made by the first BA over
  // them, reused by the next ones (BaIndex).
  BaIndex& bx = ba_index_;
  if (!(bx.made && bx.ii == ii && bx.jj == jj && bx.prior_slots == prior_slots && bx.t0 == t0 && bx.t1 == t1 &&
        bx.rows_in == target.size(0) && bx.motion_only == motion_only)) {
    bx = BaIndex();
    bx.made = true;
    bx.ii = ii, bx.jj = jj, bx.prior_slots = prior_slots;
    bx.t0 = t0, bx.t1 = t1, bx.rows_in = target.size(0), bx.motion_only = motion_only;
  }
  // The cached tensor `slot`, made by `make` when missing.
  auto cached = [](at::Tensor& slot, const auto& make) -> const at::Tensor& {
    if (!slot.defined()) slot = make();
    return slot;
  };
  auto local = [&](int64_t s) { return nv + (s - lo); };
  std::vector<int64_t> rows;
  for (int64_t k : keep) {
    const int64_t i = ii[size_t(k)], j = jj[size_t(k)];
    ei.push_back(local(i));
    ej.push_back(i == j ? stereo_v[size_t(i - lo)] : local(j));
    rows.push_back(k);
  }
  std::vector<int64_t> srows;  // the stereo rows (their targets and weights are rewritten in place below)
  for (size_t r = 0; r < rows.size(); ++r)
    if (ii[size_t(rows[r])] == jj[size_t(rows[r])]) srows.push_back(int64_t(r));
  // All rows in order (every edge inside the window): the tensors themselves, copied only when written below.
  const bool all_rows = int64_t(rows.size()) == target.size(0) && int64_t(ii.size()) == target.size(0);
  auto select = [&](const at::Tensor& t) {
    if (all_rows) {
      auto c = t.dtype() == o.dtype() ? t : t.to(o.dtype());
      return srows.empty() ? c : c.clone();
    }
    return t.index_select(0, cached(bx.rows, [&] { return ops::HostToDevice(ToTensor(rows), dev); })).to(o.dtype());
  };
  auto tgt = select(target);
  auto wgt = select(weight);
  // Source slot of every row, relative to lo.
  std::vector<int64_t> src_rel;
  for (int64_t k : rows) src_rel.push_back(ii[size_t(k)] - lo);
  const auto& tsrc = cached(bx.tsrc, [&] { return ops::HostToDevice(ToTensor(src_rel), dev); });
  at::Tensor info;  // [nf, h, w] depth information of this BA's source slots (see FrameBuffer::depth_info)
  if (!motion_only) {
    // The operator's weights (before the stereo rows become priors below), mean over (x, y), summed per source.
    info = at::zeros({nf, h, w}, o).index_add_(0, tsrc, wgt.mean(-1));
  } else if (cfg_.depth_info_thresh > 0) {
    // Pixels whose depth no DBA constrained keep their initial guess: give them no weight on the poses.
    auto di = buf_->depth_info.slice(0, lo, t1).index_select(0, tsrc);
    wgt = wgt * (di / cfg_.depth_info_thresh).clamp_max(1.0).unsqueeze(-1);
  }
  if (!grid_.defined()) grid_ = geo::CoordsGrid(h, w, o);
  {
    if (!srows.empty()) {
      // x - f b d_s with d_s = (x - x_r) / (f b)  ->  target at the virtual baseline: x - (B / b) (x - x_r).
      const auto& sr = cached(bx.srows, [&] { return ops::HostToDevice(ToTensor(srows), dev); });
      const auto& grid = grid_;
      auto t = tgt.index_select(0, sr);
      auto gx = grid.select(-1, 0).unsqueeze(0);
      const double ratio = kPriorBaseline / cfg_.baseline;
      auto tx = gx - ratio * (gx - t.select(-1, 0));
      tgt.index_copy_(0, sr, at::stack({tx, grid.select(-1, 1).unsqueeze(0).expand_as(tx)}, -1));
      auto wx = wgt.index_select(0, sr).select(-1, 0) / (ratio * ratio);
      wgt.index_copy_(0, sr, at::stack({wx, at::zeros_like(wx)}, -1));
    }
  }
  if (!prior_slots.empty()) {
    const auto& ps = cached(bx.ps, [&] { return ops::HostToDevice(ToTensor(prior_slots), dev); });
    auto ds = buf_->disps_sens.index_select(0, ps);                   // [P, h, w]
    auto f = buf_->intrinsics.index_select(0, ps).select(1, 0).view({-1, 1, 1});
    auto grid = grid_.unsqueeze(0).repeat({int64_t(prior_slots.size()), 1, 1, 1});
    auto tx = grid.select(-1, 0) - f * kPriorBaseline * ds;
    auto pt = at::stack({tx, grid.select(-1, 1)}, -1);
    const double wx = cfg_.depth_weight;
    auto scale = (f * kPriorBaseline).pow(2);
    auto pw = at::stack({(ds > 0).to(o.dtype()) * wx / scale, at::zeros_like(ds)}, -1);
    tgt = at::cat({tgt, pt}, 0);
    wgt = at::cat({wgt, pw}, 0);
    info.index_add_(0, cached(bx.ps_local, [&] { return ps - lo; }), (ds > 0).to(o.dtype()));  // a sensor depth constrains the pixel
    for (size_t p = 0; p < prior_slots.size(); ++p) {
      ei.push_back(local(prior_slots[p]));
      ej.push_back(int64_t(p) + (nv - int64_t(prior_slots.size())));
    }
  }
  // Local tensors: [virtual..., slots lo..t1).
  at::Tensor vsl, tie_x;  // the virtual frames' slots relative to lo, and their tie: the translation (-vb, 0, 0)
  if (nv > 0) {
    vsl = cached(bx.vsl, [&] { return ops::HostToDevice(ToTensor(vslot), dev) - lo; });
    tie_x = cached(bx.tie_x, [&] { return -ops::HostToDevice(torch::tensor(vbase, torch::kDouble), dev).to(o.dtype()); });
  }
  auto P = buf_->poses.slice(0, lo, t1);
  auto D = buf_->disps.slice(0, lo, t1);
  auto K = buf_->intrinsics.slice(0, lo, t1);
  auto E = eta_.slice(0, lo, t1);
  at::Tensor poses, disps, intr, eta;
  // tie(p) = (-vb, 0, 0 | 0, 0, 0, 1) * p[vs - lo]: the keyframe pose with tie_x added to its x translation -- the
  // values geo::Mul gives for a pure translation (q * identity = q, t_a + R_a t_p = tie_x + t_p), in an index_select
  // and an add instead of the SE3 product's small ops (the BA loop re-ties after every step).
  auto tie = [&](const at::Tensor& p) {
    auto r = p.index_select(0, vsl);
    r.select(1, 0).add_(tie_x);
    return r;
  };
  if (nv > 0) {
    poses = at::cat({tie(P), P}, 0);
    disps = at::cat({D.index_select(0, vsl), D}, 0);
    intr = at::cat({K.index_select(0, vsl), K}, 0);
    eta = at::cat({cached(bx.vzeros, [&] { return at::zeros({nv, h, w}, o); }), E}, 0);
  } else {
    // No virtual frames to re-tie: the steps only read their inputs (each returns new tensors), so the buffer's
    // slices themselves (the step graphs keep their own copies, as before).
    poses = ba_graphs_ ? P.clone() : P;
    disps = ba_graphs_ ? D.clone() : D;
    intr = K;
    eta = E;
  }
  ba::Options bo;
  bo.fixedp = nv + std::clamp<int64_t>(t0 - lo, 0, nf);
  bo.lm = lm;
  bo.ep = ep;
  bo.fused_step = cfg_.dba_fused;
  // Host edge lists: the DBA checks them and builds its layout on the host, then copies them without a sync.
  const auto& ti = cached(bx.ti, [&] { return ToTensor(ei); });
  const auto& tj = cached(bx.tj, [&] { return ToTensor(ej); });
  // The DBA's index structure (edge check, Schur layout, scatter indices), built once for all steps (and kept for
  // the next BA over the same edges).
  if (!motion_only && !bx.plan.data) bx.plan = ba::MakeStepPlan(ti, tj, poses.size(0), bo.fixedp, poses.device());
  const ba::StepPlan& plan = bx.plan;
  poses = poses.unsqueeze(0);
  disps = disps.unsqueeze(0);
  intr = intr.unsqueeze(0);
  eta = eta.unsqueeze(0);
  tgt = tgt.unsqueeze(0);
  wgt = wgt.unsqueeze(0);
  part.reset();
  part.emplace("steps");
  if (ba_graphs_ && !motion_only) {
    // GraphConfig::ba_graphs: the same loop (ba::RunStepsEager, op for op) as one graph replay when eligible.
    ba::VirtualTie vt;
    if (nv > 0) vt.index = vsl, vt.tx = tie_x;
    std::tie(poses, disps) = ba_graphs_->Run(plan, tgt, wgt, eta, poses, disps, intr, bo, steps, vt);
    steps = 0;  // done: the loop below does not run
  }
  for (int64_t s = 0; s < steps; ++s) {
    if (motion_only) {
      poses = ba::MotionOnlyBAStep(tgt, wgt, poses, disps, intr, ti, tj, bo);
    } else {
      std::tie(poses, disps) = ba::DenseBAStep(plan, tgt, wgt, eta, poses, disps, intr, bo);
    }
    if (nv > 0) {
      // Re-tie the virtual frames in place: `poses` is this loop's own tensor (a step's output or the setup's cat).
      auto p0 = poses[0];
      p0.narrow(0, 0, nv).copy_(tie(p0.narrow(0, nv, p0.size(0) - nv)));
    }
  }
  part.reset();
  part.emplace("write");
  buf_->poses.slice(0, lo, t1).copy_(poses[0].slice(0, nv));
  if (!motion_only) {
    buf_->disps.slice(0, lo, t1).copy_(disps[0].slice(0, nv));
    std::vector<int64_t> srcs(src_rel.begin(), src_rel.end());  // the slots whose depths the BA updated
    for (int64_t s : prior_slots) srcs.push_back(s - lo);
    std::sort(srcs.begin(), srcs.end());
    srcs.erase(std::unique(srcs.begin(), srcs.end()), srcs.end());
    const auto& us = cached(bx.written, [&] { return ops::HostToDevice(ToTensor(srcs), dev); });
    buf_->depth_info.slice(0, lo, t1).index_copy_(0, us, info.index_select(0, us));
  }
}

}  // namespace slam
}  // namespace d3flow
