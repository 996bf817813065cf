// The learnability probe: self-supervised training on one clip, measured against ground truth every step.
#include "trainer/overfit.h"

#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>

#include <torch/torch.h>

#include "common/error.h"
#include "common/log.h"
#include "common/progress.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "dataloader/shard.h"
#include "trainer/checkpoint.h"
#include "trainer/trainer.h"

namespace d3flow {
namespace train {

void OverfitOptions::Validate() const {
  const char* o = "OverfitOptions";
  D3FLOW_CHECK_OPTION(!shards.empty(), o, "shards", "(none)");
  D3FLOW_CHECK_OPTION(clip_index >= 0, o, "clip_index", std::to_string(clip_index));
  D3FLOW_CHECK_OPTION(steps >= 1, o, "steps", std::to_string(steps));
  // The identity start needs frame 1 free in the DBA, else it stays at zero motion.
  D3FLOW_CHECK_OPTION(clip.init_translation != ClipOptions::InitTranslation::kIdentity || model.ba_fixed_frames == 1,
                      o, "model.ba_fixed_frames", std::to_string(model.ba_fixed_frames) + " with init_translation identity");
  D3FLOW_CHECK_OPTION(lr > 0, o, "lr", std::to_string(lr));
  D3FLOW_CHECK_OPTION(pct_start > 0 && pct_start < 1, o, "pct_start", std::to_string(pct_start));
  D3FLOW_CHECK_OPTION(clip_grad > 0, o, "clip_grad", std::to_string(clip_grad));
  D3FLOW_CHECK_OPTION(measure_every >= 1, o, "measure_every", std::to_string(measure_every));
  D3FLOW_CHECK_OPTION(device == "auto" || device == "cpu" || device == "cuda", o, "device", device);
  clip.Validate();
  model.Validate();
  loss_options.Validate();
}

namespace {

// Poses relative to frame 0 (T_k T_0^-1) as [N, 4, 4] double.
at::Tensor RelativeToFirst(const at::Tensor& poses_b) {  // [N, 7]
  const at::Tensor p = poses_b.to(at::kDouble);
  const at::Tensor inv0 = geo::Inv(geo::Group::kSE3, p.slice(0, 0, 1)).expand_as(p);
  return geo::ToMatrix(geo::Group::kSE3, geo::Mul(geo::Group::kSE3, p, inv0));
}

}  // namespace

LearnMeasure MeasureAgainstGroundTruth(const at::Tensor& poses_in, const at::Tensor& disps_in,
                                       const at::Tensor& mask_logits, const at::Tensor& intrinsics_in,
                                       const at::Tensor& ii_in, const at::Tensor& jj_in, const at::Tensor& gt_poses_in,
                                       const at::Tensor& gt_disps_in, const at::Tensor& gt_dynamic_in,
                                       const at::Tensor& target_flow8, const at::Tensor& static_flow8,
                                       const at::Tensor& dynamic_flow, double art_threshold_px) {
  torch::NoGradGuard no_grad;
  const auto cpu = [](const at::Tensor& t) { return t.defined() ? t.detach().to(at::kCPU, at::kDouble) : t; };
  const at::Tensor poses = cpu(poses_in), disps = cpu(disps_in), K = cpu(intrinsics_in);
  const at::Tensor gt_poses = cpu(gt_poses_in), gt_disps = cpu(gt_disps_in);
  const at::Tensor ii = ii_in.to(at::kCPU, at::kLong), jj = jj_in.to(at::kCPU, at::kLong);
  TORCH_CHECK(poses.dim() == 3 && disps.dim() == 4 && gt_poses.sizes() == poses.sizes() &&
                  gt_disps.sizes() == disps.sizes(),
              "MeasureAgainstGroundTruth: poses [B,N,7] / disps [B,N,H,W] must match the ground truth's, got ",
              poses.sizes(), disps.sizes(), gt_poses.sizes(), gt_disps.sizes());
  const int64_t B = poses.size(0), N = poses.size(1), H = disps.size(2), W = disps.size(3);
  LearnMeasure m;

  // Static flow, every edge.
  const at::Tensor fe = std::get<0>(geo::InducedFlow(poses, disps, K, ii, jj));           // [B,E,H,W,2]
  const at::Tensor gt_valid_depth = (gt_disps > 0).to(at::kDouble);                        // [B,N,H,W]
  const at::Tensor gd = torch::where(gt_disps > 0, gt_disps, torch::ones_like(gt_disps));  // finite placeholder
  auto gtf = geo::InducedFlow(gt_poses, gd, K, ii, jj);
  const at::Tensor fg = std::get<0>(gtf);
  at::Tensor w = gt_valid_depth.index_select(1, ii) * std::get<1>(gtf).squeeze(-1);  // [B,E,H,W]
  const at::Tensor target = geo::CoordsGrid(H, W, fg.options()) + fg;
  const at::Tensor u = target.select(-1, 0), v = target.select(-1, 1);
  w = w * ((u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)).to(at::kDouble);
  const at::Tensor epe_all = (fe - fg).norm(2, -1);
  if (gt_dynamic_in.defined()) {
    const at::Tensor wd = w * cpu(gt_dynamic_in).index_select(1, ii);
    const double nd = wd.sum().item<double>();
    if (nd > 0) m.static_epe_movers_px = (epe_all * wd).sum().item<double>() / nd;
    w = w * (1.0 - cpu(gt_dynamic_in).index_select(1, ii));
  }
  const double count = w.sum().item<double>();
  m.pixels = int64_t(count);
  const at::Tensor& epe = epe_all;
  m.epe_px = count > 0 ? (epe * w).sum().item<double>() / count : std::numeric_limits<double>::quiet_NaN();
  m.epe8 = m.epe_px / 8.0;
  const double gt_mag = (fg.norm(2, -1) * w).sum().item<double>();
  m.flow_ratio = gt_mag > 0 ? (fe.norm(2, -1) * w).sum().item<double>() / gt_mag
                            : std::numeric_limits<double>::quiet_NaN();
  // At the 1/8 grid: the GT flow and weights at the cell centres (full-res pixel 8y + 4, 8x + 4), in 1/8-grid px.
  auto ratio8 = [&](const at::Tensor& f8_in) {
    if (!f8_in.defined() || f8_in.dim() != 5 || f8_in.size(2) * 8 != H || f8_in.size(3) * 8 != W)
      return std::numeric_limits<double>::quiet_NaN();
    const at::Tensor f8 = cpu(f8_in);
    const at::Tensor g8 = fg.slice(2, 4, H, 8).slice(3, 4, W, 8) / 8.0;  // [B,E,h,w,2]
    const at::Tensor w8 = w.slice(2, 4, H, 8).slice(3, 4, W, 8);
    const double den = (g8.norm(2, -1) * w8).sum().item<double>();
    return den > 0 ? (f8.norm(2, -1) * w8).sum().item<double>() / den : std::numeric_limits<double>::quiet_NaN();
  };
  m.target_ratio8 = ratio8(target_flow8);
  m.static_ratio8 = ratio8(static_flow8);
  const auto on_grid8 = [&](const at::Tensor& f8) {
    return f8.defined() && f8.dim() == 5 && f8.size(2) * 8 == H && f8.size(3) * 8 == W;
  };
  if (gt_dynamic_in.defined() && on_grid8(target_flow8) && on_grid8(static_flow8)) {
    const at::Tensor r8 = (cpu(target_flow8) - cpu(static_flow8)).norm(2, -1) * 8.0;  // [B,E,h,w], image px
    const at::Tensor g8 = cpu(gt_dynamic_in).index_select(1, ii).slice(2, 4, H, 8).slice(3, 4, W, 8) > 0.5;
    const double nd = g8.sum().item<double>(), ns = (~g8).sum().item<double>();
    if (nd > 0) m.tres_mean_dynamic = (r8 * g8.to(r8.scalar_type())).sum().item<double>() / nd;
    if (ns > 0) m.tres_mean_static = (r8 * (~g8).to(r8.scalar_type())).sum().item<double>() / ns;
    if (nd > 0) {
      const at::Tensor art = r8 > art_threshold_px;
      const double uni = (art | g8).sum().item<double>();
      m.target_art_iou = uni > 0 ? (art & g8).sum().item<double>() / uni : 0.0;
    }
  }

  // Poses relative to frame 0, the estimate scaled by the GT baseline of frames 0-1.
  double rot = 0, tr = 0, tr_rel = 0;
  int64_t n = 0;
  for (int64_t b = 0; b < B; ++b) {
    const at::Tensor Te = RelativeToFirst(poses[b]), Tg = RelativeToFirst(gt_poses[b]);  // [N,4,4]
    const double ne = Te[1].slice(0, 0, 3).select(1, 3).norm().item<double>();
    const double ng = Tg[1].slice(0, 0, 3).select(1, 3).norm().item<double>();
    const double s = ne > 1e-12 ? ng / ne : 0.0;
    double mean_t = 0;
    for (int64_t k = 1; k < N; ++k) mean_t += Tg[k].slice(0, 0, 3).select(1, 3).norm().item<double>() / double(N - 1);
    for (int64_t k = 1; k < N; ++k) {
      const at::Tensor Re = Te[k].slice(0, 0, 3).slice(1, 0, 3), Rg = Tg[k].slice(0, 0, 3).slice(1, 0, 3);
      const double c = std::clamp((torch::trace(torch::matmul(Re.transpose(0, 1), Rg)).item<double>() - 1.0) / 2.0,
                                  -1.0, 1.0);
      rot += std::acos(c) * 180.0 / M_PI;
      const at::Tensor te = Te[k].slice(0, 0, 3).select(1, 3) * s, tg = Tg[k].slice(0, 0, 3).select(1, 3);
      const double e = (te - tg).norm().item<double>();
      tr += e;
      tr_rel += mean_t > 1e-12 ? e / mean_t : 0.0;
      ++n;
    }
  }
  m.rot_deg = n ? rot / double(n) : 0;
  m.trans_m = n ? tr / double(n) : 0;
  m.trans_rel = n ? tr_rel / double(n) : 0;

  // Dynamic mask: predicted dynamic where M_d < 0.5.
  m.mask_iou = std::numeric_limits<double>::quiet_NaN();
  if (mask_logits.defined()) {
    const at::Tensor md = torch::sigmoid(cpu(mask_logits)).mean(-1);  // [B,E,H,W]
    const at::Tensor pred = md < 0.5;
    m.dynamic_fraction = pred.to(at::kDouble).mean().item<double>();
    if (gt_dynamic_in.defined()) {
      const at::Tensor g = cpu(gt_dynamic_in).index_select(1, ii) > 0.5;
      const double inter = (pred & g).sum().item<double>(), uni = (pred | g).sum().item<double>();
      if (g.sum().item<double>() > 0) m.mask_iou = uni > 0 ? inter / uni : 0.0;
      const double nd = g.sum().item<double>(), ns = (~g).sum().item<double>();
      if (nd > 0) m.mask_mean_dynamic = (md * g.to(md.scalar_type())).sum().item<double>() / nd;
      if (ns > 0) m.mask_mean_static = (md * (~g).to(md.scalar_type())).sum().item<double>() / ns;
    }
  }
  if (dynamic_flow.defined() && gt_dynamic_in.defined()) {
    const at::Tensor fd = cpu(dynamic_flow).norm(2, -1);  // [B,E,H,W]
    const at::Tensor g = cpu(gt_dynamic_in).index_select(1, ii) > 0.5;
    TORCH_CHECK(fd.sizes() == g.sizes(), "MeasureAgainstGroundTruth: dynamic_flow must be [B,E,H,W,2], got ",
                dynamic_flow.sizes());
    const double nd = g.sum().item<double>(), ns = (~g).sum().item<double>();
    if (nd > 0) m.fd_mean_dynamic = (fd * g.to(fd.scalar_type())).sum().item<double>() / nd;
    if (ns > 0) m.fd_mean_static = (fd * (~g).to(fd.scalar_type())).sum().item<double>() / ns;
    if (nd > 0) {
      const at::Tensor art = fd > art_threshold_px;  // M_art's dynamic pixels
      const double uni = (art | g).sum().item<double>();
      m.art_iou = uni > 0 ? (art & g).sum().item<double>() / uni : 0.0;
    }
  }
  return m;
}

OverfitResult RunOverfit(const OverfitOptions& o_in) {
  OverfitOptions o = o_in;
  o.clip.augment.enabled = false;
  o.Validate();
  const c10::Device device = PickDevice(o.device, o.threads);
  OverfitResult result;
  result.device = device.str();

  // The training clip: the production loader, no ground truth.
  ClipLoader train_loader(o.shards, o.clip, o.seed, /*read_ground_truth=*/false);
  const int64_t gt_before = data::ShardReader::GroundTruthAccessCount();
  Batch batch = train_loader.Load({o.clip_index});
  result.gt_reads_by_training = data::ShardReader::GroundTruthAccessCount() - gt_before;
  // The measurement copy of the same clip (same index, same deterministic crop), ground truth included.
  Batch gt;
  {
    ClipLoader gt_loader(o.shards, o.clip, o.seed, /*read_ground_truth=*/true);
    gt = gt_loader.Load({o.clip_index});
  }
  TORCH_CHECK(torch::equal(gt.clip.images, batch.clip.images), "overfit: the measurement clip differs");
  auto to_dev = [&](at::Tensor& t) {
    if (t.defined()) t = t.to(device);
  };
  to_dev(batch.clip.images), to_dev(batch.clip.prior_mask), to_dev(batch.clip.intrinsics), to_dev(batch.clip.ii);
  to_dev(batch.clip.jj), to_dev(batch.init_poses);

  torch::manual_seed(o.seed);
  ModelOptions mo = o.model;
  mo.static_flow_only = o.loss_options.variant == losses::Variant::kStaticFlow;
  std::unique_ptr<Model> model = MakeModel(mo);
  torch::nn::Module& module = model->module();
  if (!o.init.empty()) {
    const std::string kind = InitModel(o.init, module);
    D3FLOW_LOG(kInfo) << "overfit: initialised from " << o.init << " (" << kind << ")";
  }
  module.to(device);
  module.train();
  std::vector<at::Tensor> params = module.parameters();
  torch::optim::Adam opt(params, torch::optim::AdamOptions(o.lr).weight_decay(1e-5));

  const at::Tensor& K = batch.clip.intrinsics;
  {
    const int64_t Bn = batch.clip.images.size(0), N = batch.clip.images.size(1);
    const at::Tensor d1 = torch::ones({Bn, N, batch.clip.images.size(3), batch.clip.images.size(4)},
                                      batch.clip.images.options());
    result.init = MeasureAgainstGroundTruth(batch.init_poses, d1, at::Tensor(), K, batch.clip.ii, batch.clip.jj,
                                            gt.gt_poses, gt.gt_disps, gt.gt_dynamic);
  }

  std::ofstream csv;
  if (!o.log_csv.empty()) {
    csv.open(o.log_csv, std::ios::trunc);
    if (!csv) throw IoError(o.log_csv, "cannot write the overfit log");
    csv << "step,loss,geo,flow,prior_mask,art_mask,dyn_l1,epe8,epe_px,rot_deg,trans_m,trans_rel,mask_iou,"
           "dynamic_fraction,lr,flow_ratio,target_ratio8,static_ratio8,mask_mean_dynamic,mask_mean_static,"
           "fd_mean_dynamic,fd_mean_static,art_iou,tres_mean_dynamic,tres_mean_static,target_art_iou,"
           "static_epe_movers_px\n";
    csv << "init,,,,,,," << result.init.epe8 << "," << result.init.epe_px << "," << result.init.rot_deg << ","
        << result.init.trans_m << "," << result.init.trans_rel << ",,,," << result.init.flow_ratio << ",,,,,,,,,,,\n";
  }
  ProgressBar bar("overfit", o.steps, o.progress);
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t t = 0; t < o.steps; ++t) {
    const double lr = OneCycleLr(t, o.steps, o.lr, o.pct_start, /*cosine=*/true);
    for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
    opt.zero_grad();
    std::vector<losses::Estimate> est = model->Forward(batch);
    losses::LossResult r = losses::SelfSupervisedLoss(batch.clip, est, o.loss_options);
    const double loss = r.total.item<double>();
    const bool measure = t % o.measure_every == 0 || t + 1 == o.steps;
    OverfitRecord rec;
    if (measure) {
      rec.step = t;
      rec.loss = loss;
      for (auto& kv : r.terms) rec.terms[kv.first] = kv.second.item<double>();
      const losses::Estimate& e = est.back();
      rec.m = MeasureAgainstGroundTruth(e.poses, e.disps, mo.static_flow_only ? at::Tensor() : e.mask_logits, K,
                                        batch.clip.ii, batch.clip.jj, gt.gt_poses, gt.gt_disps, gt.gt_dynamic,
                                        e.target_flow8, e.static_flow8,
                                        mo.static_flow_only ? at::Tensor() : e.dynamic_flow,
                                        o.loss_options.art_threshold_px);
    }
    if (std::isfinite(loss)) {
      r.total.backward();
      const double gn = torch::nn::utils::clip_grad_norm_(params, o.clip_grad);
      if (std::isfinite(gn)) opt.step();
    }
    if (measure) {
      if (csv) {
        auto term = [&](const char* k) { return rec.terms.count(k) ? rec.terms[k] : 0.0; };
        csv << t << "," << loss << "," << term("geo") << "," << term("flow") << "," << term("prior_mask") << ","
            << term("art_mask") << "," << term("dyn_l1") << "," << rec.m.epe8 << "," << rec.m.epe_px << ","
            << rec.m.rot_deg << ","
            << rec.m.trans_m << "," << rec.m.trans_rel << "," << rec.m.mask_iou << "," << rec.m.dynamic_fraction
            << "," << lr << "," << rec.m.flow_ratio << "," << rec.m.target_ratio8 << "," << rec.m.static_ratio8 << ","
            << rec.m.mask_mean_dynamic << "," << rec.m.mask_mean_static << "," << rec.m.fd_mean_dynamic << ","
            << rec.m.fd_mean_static << "," << rec.m.art_iou << "," << rec.m.tres_mean_dynamic << ","
            << rec.m.tres_mean_static << "," << rec.m.target_art_iou << "," << rec.m.static_epe_movers_px << "\n";
        csv.flush();
      }
      result.records.push_back(rec);
      char buf[160];
      std::snprintf(buf, sizeof(buf), "loss %.4f epe8 %.3f rot %.3f deg trans %.4f m iou %.2f", loss, rec.m.epe8,
                    rec.m.rot_deg, rec.m.trans_m, rec.m.mask_iou);
      bar.Update(t + 1, buf);
    } else {
      bar.Update(t + 1);
    }
  }
  bar.Finish();
  result.seconds_per_step =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / double(o.steps);
  return result;
}

}  // namespace train
}  // namespace d3flow
