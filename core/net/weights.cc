// D3FlowNet checkpoint IO and DROID state-dict import.
#include "core/net/weights.h"

#include <cmath>
#include <fstream>
#include <iterator>
#include <map>

#include <torch/csrc/jit/serialization/pickle.h>
#include <torch/torch.h>

#include "common/error.h"

namespace d3flow {
namespace net {
namespace {

constexpr const char* kVersionKey = "__d3flow_checkpoint_version";
// Optional int64 [1]: 0 = trained as the SF ablation (no dynamic branch); absent = 1 (the dual-flow model).
constexpr const char* kDynamicBranchKey = "__d3flow_dynamic_branch";
constexpr const char* kFilterThreshKey = "__d3flow_filter_thresh";
constexpr const char* kKeyframeThreshKey = "__d3flow_keyframe_thresh";
constexpr const char* kMotionDampingKey = "__d3flow_motion_damping";

std::map<std::string, at::Tensor> NamedState(D3FlowNet& model) {
  std::map<std::string, at::Tensor> out;
  for (const auto& p : model->named_parameters()) out[p.key()] = p.value();
  for (const auto& p : model->named_buffers()) out[p.key()] = p.value();
  return out;
}

std::string Shape(const at::Tensor& t) {
  std::ostringstream s;
  s << t.sizes();
  return s.str();
}

// Reads a {name: tensor} file: torch.save'd dict (pickle zip) or a torch::serialize archive.
std::map<std::string, at::Tensor> ReadNamedTensors(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path, "cannot open");
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::map<std::string, at::Tensor> out;
  try {
    auto iv = torch::pickle_load(bytes);
    if (iv.isGenericDict()) {
      for (const auto& kv : iv.toGenericDict()) {
        if (kv.key().isString() && kv.value().isTensor()) out[kv.key().toStringRef()] = kv.value().toTensor();
      }
      return out;
    }
  } catch (const c10::Error&) {
    // not a pickle; try the archive format below
  }
  try {
    torch::serialize::InputArchive ar;
    ar.load_from(path, torch::kCPU);
    for (const auto& k : ar.keys()) {
      at::Tensor t;
      if (ar.try_read(k, t)) out[k] = t;
    }
  } catch (const c10::Error& e) {
    throw IoError(path, std::string("neither a torch.save'd dict nor a torch::serialize archive: ") + e.what_without_backtrace());
  }
  return out;
}

bool ValidFilterThresh(double t) { return std::isfinite(t) && t >= 0; }
bool ValidKeyframeThresh(double k) { return k == -1 || (std::isfinite(k) && k >= 0); }
bool ValidMotionDamping(double d) { return d == -1 || (std::isfinite(d) && d >= 0 && d <= 1); }

// One recorded scalar: absent = keep *value; present = one finite value that `valid` accepts, else IoError.
void ReadMetaScalar(torch::serialize::InputArchive& ar, const std::string& path, const char* key,
                    bool (*valid)(double), const char* rule, double* value) {
  at::Tensor t;
  if (!ar.try_read(key, t)) return;
  if (t.numel() != 1) throw IoError(path, std::string(key) + " must hold one value");
  const double v = t.to(at::kDouble).item<double>();
  if (!valid(v) || v == -1) throw IoError(path, std::string(key) + " = " + std::to_string(v) + " (" + rule + ")");
  *value = v;
}

}  // namespace

void SaveCheckpoint(D3FlowNet& model, const std::string& path, const CheckpointMeta& meta) {
  if (!ValidFilterThresh(meta.filter_thresh))
    throw InvalidArgument(path + ": CheckpointMeta::filter_thresh must be finite and >= 0, got " +
                          std::to_string(meta.filter_thresh));
  if (!ValidKeyframeThresh(meta.keyframe_thresh))
    throw InvalidArgument(path + ": CheckpointMeta::keyframe_thresh must be -1 (none) or finite and >= 0, got " +
                          std::to_string(meta.keyframe_thresh));
  if (!ValidMotionDamping(meta.motion_damping))
    throw InvalidArgument(path + ": CheckpointMeta::motion_damping must be -1 (none) or in [0, 1], got " +
                          std::to_string(meta.motion_damping));
  torch::serialize::OutputArchive ar;
  for (const auto& kv : NamedState(model)) {
    at::Tensor t = kv.second.detach().cpu();
    if (meta.fp16 && t.is_floating_point()) t = t.to(torch::kHalf);
    ar.write(kv.first, t, kv.second.is_floating_point() ? false : true);
  }
  ar.write(kVersionKey, torch::tensor({int64_t{1}}), /*is_buffer=*/true);
  ar.write(kDynamicBranchKey, torch::tensor({int64_t{model->options().dynamic_branch ? 1 : 0}}), /*is_buffer=*/true);
  if (meta.filter_thresh > 0)
    ar.write(kFilterThreshKey, torch::tensor({meta.filter_thresh}, torch::kDouble), /*is_buffer=*/true);
  if (meta.keyframe_thresh >= 0)
    ar.write(kKeyframeThreshKey, torch::tensor({meta.keyframe_thresh}, torch::kDouble), /*is_buffer=*/true);
  if (meta.motion_damping >= 0)
    ar.write(kMotionDampingKey, torch::tensor({meta.motion_damping}, torch::kDouble), /*is_buffer=*/true);
  try {
    ar.save_to(path);
  } catch (const c10::Error& e) {
    throw IoError(path, e.what_without_backtrace());
  }
}

CheckpointMeta LoadCheckpoint(D3FlowNet& model, const std::string& path) {
  torch::serialize::InputArchive ar;
  try {
    ar.load_from(path, torch::kCPU);
  } catch (const c10::Error& e) {
    throw IoError(path, e.what_without_backtrace());
  }
  at::Tensor version;
  if (!ar.try_read(kVersionKey, version)) throw IoError(path, "not a d3flow checkpoint (no version entry)");
  at::Tensor dynamic_branch;
  model->set_dynamic_branch(!ar.try_read(kDynamicBranchKey, dynamic_branch) || dynamic_branch.item<int64_t>() != 0);
  CheckpointMeta meta;
  at::Tensor thresh;
  if (ar.try_read(kFilterThreshKey, thresh)) {
    if (thresh.numel() != 1) throw IoError(path, std::string(kFilterThreshKey) + " must hold one value");
    meta.filter_thresh = thresh.to(at::kDouble).item<double>();
    if (!ValidFilterThresh(meta.filter_thresh))
      throw IoError(path, std::string(kFilterThreshKey) + " = " + std::to_string(meta.filter_thresh) +
                              " (must be finite and >= 0)");
  }
  ReadMetaScalar(ar, path, kKeyframeThreshKey, ValidKeyframeThresh, "must be finite and >= 0", &meta.keyframe_thresh);
  ReadMetaScalar(ar, path, kMotionDampingKey, ValidMotionDamping, "must be in [0, 1]", &meta.motion_damping);
  torch::NoGradGuard ng;
  for (auto& kv : NamedState(model)) {
    at::Tensor t;
    if (!ar.try_read(kv.first, t)) throw InvalidArgument(path + ": parameter '" + kv.first + "' is missing");
    if (!t.sizes().equals(kv.second.sizes())) {
      throw InvalidArgument(path + ": parameter '" + kv.first + "' has shape " + Shape(t) + ", the model expects " +
                            Shape(kv.second));
    }
    if (t.scalar_type() == torch::kHalf) meta.fp16 = true;
    kv.second.copy_(t);  // float16 files: converted to the model's dtype here
  }
  return meta;
}

CheckpointMeta AverageCheckpoints(D3FlowNet& model, const std::vector<std::string>& paths,
                                  const std::vector<double>& weights) {
  if (paths.empty()) throw InvalidArgument("AverageCheckpoints: no checkpoint to average");
  if (weights.size() != paths.size())
    throw InvalidArgument("AverageCheckpoints: " + std::to_string(paths.size()) + " checkpoints but " +
                          std::to_string(weights.size()) + " weights");
  double total = 0;
  for (size_t i = 0; i < weights.size(); ++i) {
    if (!std::isfinite(weights[i]) || weights[i] < 0)
      throw InvalidArgument(paths[i] + ": averaging weight must be finite and >= 0, got " + std::to_string(weights[i]));
    total += weights[i];
  }
  if (!(total > 0)) throw InvalidArgument("AverageCheckpoints: the weights sum to 0");
  torch::NoGradGuard ng;
  std::map<std::string, at::Tensor> sum;
  CheckpointMeta first;
  bool dynamic_branch = true;
  for (size_t i = 0; i < paths.size(); ++i) {
    D3FlowNet one(model->options());
    const CheckpointMeta meta = LoadCheckpoint(one, paths[i]);
    if (i == 0) {
      first = meta;
      dynamic_branch = one->options().dynamic_branch;
    } else if (one->options().dynamic_branch != dynamic_branch) {
      const char* kind = dynamic_branch ? "SF-ablation weights (no dynamic branch)" : "dual-flow weights";
      throw InvalidArgument(paths[i] + ": " + kind + " cannot be averaged with " + paths[0]);
    }
    for (const auto& kv : NamedState(one)) {
      if (!kv.second.is_floating_point()) {
        if (i == 0) sum[kv.first] = kv.second.clone();
        continue;
      }
      at::Tensor w = kv.second.to(torch::kDouble) * (weights[i] / total);
      auto it = sum.find(kv.first);
      if (it == sum.end()) sum[kv.first] = w;
      else it->second.add_(w);
    }
  }
  model->set_dynamic_branch(dynamic_branch);
  for (auto& kv : NamedState(model)) kv.second.copy_(sum.at(kv.first));
  return first;
}

DroidLoadReport LoadDroidStateDict(D3FlowNet& model, const std::string& path) {
  auto file = ReadNamedTensors(path);
  auto ours = NamedState(model);
  DroidLoadReport report;
  torch::NoGradGuard ng;
  std::map<std::string, bool> seen;
  for (auto& kv : file) {
    std::string name = kv.first;
    if (name.rfind("module.", 0) == 0) name = name.substr(7);
    auto it = ours.find(name);
    if (it == ours.end()) {
      report.unused.push_back(kv.first);
      continue;
    }
    at::Tensor t = kv.second;
    const bool two_channel_head = name.rfind("update.weight.2.", 0) == 0 || name.rfind("update.delta.2.", 0) == 0;
    if (two_channel_head && t.dim() >= 1 && t.size(0) > 2) t = t.slice(0, 0, 2);  // DROID's demo does [:2]
    if (!t.sizes().equals(it->second.sizes())) {
      throw InvalidArgument(path + ": DROID tensor '" + kv.first + "' has shape " + Shape(t) + ", our '" + name +
                            "' has " + Shape(it->second));
    }
    it->second.copy_(t);
    report.loaded.push_back(name);
    seen[name] = true;
  }
  for (const auto& p : model->named_parameters()) {
    if (!seen.count(p.key())) report.not_in_file.push_back(p.key());
  }
  if (!report.loaded.empty()) model->update()->ZeroDynamicEncoderOutput();
  return report;
}

int64_t CountParameters(D3FlowNet& model, const std::string& prefix) {
  int64_t n = 0;
  for (const auto& p : model->named_parameters()) {
    if (p.key().rfind(prefix, 0) == 0) n += p.value().numel();
  }
  return n;
}

}  // namespace net
}  // namespace d3flow
