// `d3flow mask-iou` (trainer/mask_iou.h).
#include "trainer/mask_iou.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include <torch/torch.h>

#include "common/error.h"
#include "common/log.h"
#include "common/progress.h"
#include "dataloader/shard.h"
#include "trainer/checkpoint.h"

namespace d3flow {
namespace train {

void MaskIouOptions::Validate() const {
  const std::string o = "MaskIouOptions";
  D3FLOW_CHECK_OPTION(!shard.empty(), o, "shard", "''");
  D3FLOW_CHECK_OPTION(clips_per_sequence >= 1, o, "clips_per_sequence", std::to_string(clips_per_sequence));
  D3FLOW_CHECK_OPTION(device == "auto" || device == "cpu" || device == "cuda", o, "device", device);
  model.Validate();
  clip.Validate();
}

double MaskIoU(const at::Tensor& a, const at::Tensor& b) {
  TORCH_CHECK(a.sizes() == b.sizes(), "MaskIoU: shapes differ: ", a.sizes(), " vs ", b.sizes());
  const at::Tensor pa = a.to(at::kBool), pb = b.to(at::kBool);
  const double inter = (pa & pb).sum().item<double>(), uni = (pa | pb).sum().item<double>();
  return uni > 0 ? inter / uni : std::numeric_limits<double>::quiet_NaN();
}

MaskIouResult RunMaskIou(const MaskIouOptions& options) {
  options.Validate();
  torch::manual_seed(0);
  std::unique_ptr<Model> model = MakeModel(options.model);
  if (!options.weights.empty()) InitModel(options.weights, model->module());
  return RunMaskIou(options, model.get());
}

MaskIouResult RunMaskIou(const MaskIouOptions& o_in, Model* model) {
  MaskIouOptions o = o_in;
  o.clip.augment.enabled = false;
  o.Validate();
  const c10::Device device = PickDevice(o.device, o.threads);
  MaskIouResult result;
  result.device = device.str();

  data::ShardReader masks(o.shard);  // the measurement's own reader (ground truth)
  for (const auto& s : masks.sequences()) {
    if (!s.has_ground_truth) {
      throw InvalidArgument("shard " + o.shard + " sequence " + s.name +
                            ": no gt/ group (prepare it without --no-gt, with object masks: docs/data.md)");
    }
  }
  const int64_t gt_before = data::ShardReader::GroundTruthAccessCount();
  ClipLoader loader({ShardSpec{o.shard, 1.0}}, o.clip, /*seed=*/0, /*read_ground_truth=*/false);
  // Clip starts by sequence, in sampler order.
  std::map<int, std::vector<int64_t>> by_seq;
  for (int64_t g = 0; g < loader.epoch_size(); ++g) by_seq[loader.Sample(g).sequence].push_back(g);
  std::vector<std::pair<int, std::vector<int64_t>>> picks;
  int64_t total = 0;
  for (auto& kv : by_seq) {
    std::vector<int64_t> g = kv.second;
    std::sort(g.begin(), g.end(), [&](int64_t a, int64_t b) { return loader.Sample(a).frames[0] < loader.Sample(b).frames[0]; });
    std::vector<int64_t> chosen;
    const int k = std::min<int>(o.clips_per_sequence, int(g.size()));
    for (int i = 0; i < k; ++i) chosen.push_back(g[size_t((2 * i + 1) * g.size() / (2 * size_t(k)))]);
    total += int64_t(chosen.size());
    picks.emplace_back(kv.first, chosen);
  }

  model->module().to(device);
  model->module().eval();
  torch::NoGradGuard ng;

  ProgressBar bar("mask-iou", total, o.progress);
  double inter_all = 0, union_all = 0, iou_sum = 0;
  int64_t done = 0, seq_with_iou = 0;
  for (const auto& [seq, clips] : picks) {
    const data::ShardSequenceInfo& info = masks.sequences()[size_t(seq)];
    const data::ShardGroundTruth gt = masks.OpenGroundTruth(seq);
    if (!gt.has_dynamic_mask())
      throw InvalidArgument("shard " + o.shard + " sequence " + info.name + ": gt/ has no dynamic_mask");
    MaskIouSequence r;
    r.name = info.name;
    double iou = 0, pf = 0, gf = 0;
    int with_gt = 0;
    for (int64_t g : clips) {
      Batch b = loader.Load({g});
      const int64_t N = b.clip.images.size(1), H = b.clip.images.size(3), W = b.clip.images.size(4);
      const int64_t oy = (info.height - H) / 2, ox = (info.width - W) / 2;  // the loader's centre crop
      const data::ShardFrame f0 = masks.ReadFrame(seq, b.refs[0].frames[0]);
      const at::Tensor im0 = torch::from_blob(const_cast<uint8_t*>(f0.image.data.data()),
                                              {f0.image.height, f0.image.width, 3}, torch::kUInt8)
                                 .permute({2, 0, 1}).slice(1, oy, oy + H).slice(2, ox, ox + W).to(torch::kFloat32);
      if (!torch::equal(im0, b.clip.images[0][0]))
        throw InvalidArgument("mask-iou: the clip loader's crop of " + info.name + " is not the centre crop (a "
                              "crop size other than the shard's? prepare the shard at a multiple of 8)");
      std::vector<at::Tensor> gts;
      for (int64_t k = 0; k < N; ++k) {
        const data::ImageU8 m = gt.DynamicMask(b.refs[0].frames[size_t(k)]);
        gts.push_back((torch::from_blob(const_cast<uint8_t*>(m.data.data()), {m.height, m.width}, torch::kUInt8) == 0)
                          .slice(0, oy, oy + H).slice(1, ox, ox + W).clone());
      }
      const at::Tensor gt_dyn = torch::stack(gts);  // [N,H,W], true = dynamic
      auto to_dev = [&](at::Tensor& t) {
        if (t.defined()) t = t.to(device);
      };
      to_dev(b.clip.images), to_dev(b.clip.prior_mask), to_dev(b.clip.intrinsics), to_dev(b.clip.ii);
      to_dev(b.clip.jj), to_dev(b.init_poses);
      std::vector<losses::Estimate> est = model->Forward(b);
      if (!est.back().mask_logits.defined()) throw InvalidArgument("mask-iou: the model gives no dynamic mask (SF variant?)");
      const at::Tensor md = torch::sigmoid(est.back().mask_logits.to(torch::kCPU, torch::kFloat32)).mean(-1)[0];  // [E,H,W]
      const at::Tensor pred = md < 0.5;
      const at::Tensor g_e = gt_dyn.index_select(0, b.clip.ii.to(torch::kCPU));  // each edge's source frame
      TORCH_CHECK(pred.sizes() == g_e.sizes(), "mask-iou: mask ", pred.sizes(), " vs GT ", g_e.sizes());
      const double inter = (pred & g_e).sum().item<double>(), uni = (pred | g_e).sum().item<double>();
      inter_all += inter;
      union_all += uni;
      pf += pred.to(torch::kDouble).mean().item<double>();
      gf += g_e.to(torch::kDouble).mean().item<double>();
      if (g_e.any().item<bool>()) {
        iou += uni > 0 ? inter / uni : 0.0;
        ++with_gt;
      }
      ++r.clips;
      bar.Update(++done, info.name);
    }
    r.iou = with_gt ? iou / with_gt : std::numeric_limits<double>::quiet_NaN();
    r.predicted_fraction = r.clips ? pf / r.clips : 0;
    r.gt_fraction = r.clips ? gf / r.clips : 0;
    if (with_gt) iou_sum += r.iou, ++seq_with_iou;
    result.sequences.push_back(r);
  }
  bar.Finish();
  result.mean_iou = seq_with_iou ? iou_sum / double(seq_with_iou) : std::numeric_limits<double>::quiet_NaN();
  result.pooled_iou = union_all > 0 ? inter_all / union_all : std::numeric_limits<double>::quiet_NaN();
  // The measurement reader opened gt/ once per sequence; the loader must not have.
  result.gt_reads_by_loader = data::ShardReader::GroundTruthAccessCount() - gt_before - int64_t(picks.size());
  return result;
}

}  // namespace train
}  // namespace d3flow
