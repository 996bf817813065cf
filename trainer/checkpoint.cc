// Atomic training checkpoints (temp -> fsync -> rename) and their discovery for --resume auto.
#include "trainer/checkpoint.h"

#include <fcntl.h>
#include <unistd.h>

#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <vector>

#include "common/dir.h"
#include "common/error.h"
#include "common/log.h"

namespace d3flow {
namespace train {

namespace fs = std::filesystem;

std::string CheckpointPath(const std::string& dir, int64_t step) {
  char name[64];
  std::snprintf(name, sizeof(name), "ckpt-%09lld.pt", static_cast<long long>(step));
  return (fs::path(dir) / name).string();
}

namespace {

void FsyncPath(const std::string& path, bool directory) {
  const int fd = ::open(path.c_str(), directory ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
  if (fd < 0) throw IoError(path, "cannot open for fsync");
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) throw IoError(path, "fsync failed");
}

bool ParseStep(const fs::path& p, int64_t* step) {
  const std::string n = p.filename().string();
  if (n.size() != 17 || n.rfind("ckpt-", 0) != 0 || n.substr(14) != ".pt") return false;
  try {
    *step = std::stoll(n.substr(5, 9));
  } catch (const std::exception&) {
    return false;
  }
  return true;
}

std::vector<std::pair<int64_t, std::string>> List(const std::string& dir) {
  std::vector<std::pair<int64_t, std::string>> out;
  for (const DirEntry& e : ListDir(dir)) {
    int64_t s = 0;
    if (e.is_file && ParseStep(fs::path(e.path), &s)) out.emplace_back(s, e.path);
  }
  std::sort(out.begin(), out.end());
  return out;
}

at::Tensor I64(int64_t v) { return torch::tensor({v}, torch::kInt64); }

}  // namespace

void SaveCheckpoint(const std::string& dir, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                    const TrainState& state, int keep) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw IoError(dir, "cannot create the checkpoint folder: " + ec.message());
  const std::string path = CheckpointPath(dir, state.step);
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  try {
    torch::serialize::OutputArchive ar;
    torch::serialize::OutputArchive model_ar;
    model.save(model_ar);
    ar.write("model", model_ar);
    if (optimizer) {
      torch::serialize::OutputArchive opt_ar;
      optimizer->save(opt_ar);
      ar.write("optimizer", opt_ar);
    }
    ar.write("meta_step", I64(state.step));
    ar.write("meta_samples_seen", I64(state.samples_seen));
    ar.write("meta_nonfinite_steps", I64(state.nonfinite_steps));
    ar.write("meta_seed", I64(state.seed));
    ar.write("meta_world_size", I64(state.world_size));
    ar.write("meta_total_steps", I64(state.total_steps));
    ar.write("meta_rng_cpu", at::detail::getDefaultCPUGenerator().get_state());
    ar.save_to(tmp);
    FsyncPath(tmp, false);
    fs::rename(tmp, path);
    FsyncPath(dir, true);
  } catch (const IoError&) {
    fs::remove(tmp, ec);
    throw;
  } catch (const std::exception& e) {
    fs::remove(tmp, ec);
    throw IoError(path, std::string("writing the checkpoint failed: ") + e.what());
  }
  if (keep > 0) {
    auto all = List(dir);
    for (size_t i = 0; i + size_t(keep) < all.size(); ++i) fs::remove(all[i].second, ec);
  }
}

std::string LatestCheckpoint(const std::string& dir) {
  auto all = List(dir);
  return all.empty() ? std::string() : all.back().second;
}

namespace {

void OpenArchive(const std::string& path, torch::serialize::InputArchive* ar) {
  try {
    ar->load_from(path);
  } catch (const std::exception& e) {
    throw IoError(path, std::string("not a readable checkpoint: ") + e.what());
  }
}

// LoadCheckpoint on an archive already read from `path`.
TrainState LoadFromArchive(torch::serialize::InputArchive& ar, const std::string& path, torch::nn::Module& model,
                           torch::optim::Optimizer* optimizer, bool restore_rng) {
  // Module::load replaces tensors without checking shapes: compare them ourselves.
  std::vector<std::pair<std::string, std::vector<int64_t>>> shapes;
  for (const auto& kv : model.named_parameters()) shapes.emplace_back(kv.key(), kv.value().sizes().vec());
  for (const auto& kv : model.named_buffers()) shapes.emplace_back(kv.key(), kv.value().sizes().vec());
  try {
    torch::serialize::InputArchive model_ar;
    ar.read("model", model_ar);
    model.load(model_ar);
  } catch (const std::exception& e) {
    throw InvalidArgument("checkpoint " + path + ": the model does not match: " + e.what());
  }
  size_t k = 0;
  for (const auto& kv : model.named_parameters()) {
    if (kv.value().sizes().vec() != shapes[k++].second) {
      throw InvalidArgument("checkpoint " + path + ": parameter " + kv.key() + " has another shape than the model's");
    }
  }
  for (const auto& kv : model.named_buffers()) {
    if (kv.value().sizes().vec() != shapes[k++].second) {
      throw InvalidArgument("checkpoint " + path + ": buffer " + kv.key() + " has another shape than the model's");
    }
  }
  if (optimizer) {
    torch::serialize::InputArchive opt_ar;
    if (!ar.try_read("optimizer", opt_ar)) throw InvalidArgument("checkpoint " + path + " has no optimizer state");
    optimizer->load(opt_ar);
  }
  TrainState s;
  auto get = [&](const char* key, int64_t* v) {
    at::Tensor t;
    if (ar.try_read(key, t)) *v = t.item<int64_t>();
  };
  get("meta_step", &s.step);
  get("meta_samples_seen", &s.samples_seen);
  get("meta_nonfinite_steps", &s.nonfinite_steps);
  get("meta_seed", &s.seed);
  get("meta_world_size", &s.world_size);
  get("meta_total_steps", &s.total_steps);
  at::Tensor rng;
  if (restore_rng && ar.try_read("meta_rng_cpu", rng)) {
    at::Generator gen = at::detail::getDefaultCPUGenerator();  // shares the global generator's state
    std::lock_guard<std::mutex> lock(gen.mutex());
    gen.set_state(rng);
  }
  D3FLOW_LOG(kInfo) << "checkpoint " << path << ": step " << s.step << ", samples " << s.samples_seen;
  return s;
}

}  // namespace

TrainState LoadCheckpoint(const std::string& path, torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                          bool restore_rng) {
  torch::serialize::InputArchive ar;
  OpenArchive(path, &ar);
  return LoadFromArchive(ar, path, model, optimizer, restore_rng);
}

std::string InitModel(const std::string& path, torch::nn::Module& model) {
  torch::serialize::InputArchive ar;
  OpenArchive(path, &ar);
  torch::serialize::InputArchive model_ar;
  if (ar.try_read("model", model_ar)) {
    LoadFromArchive(ar, path, model, nullptr, /*restore_rng=*/false);
    return "training";
  }
  at::Tensor version;  // the key core/net/weights.cc writes (kVersionKey); the trainer builds without d3flow_net too
  if (!ar.try_read("__d3flow_checkpoint_version", version)) {
    throw IoError(path, "neither a training checkpoint (no 'model' entry) nor a network checkpoint from d3flow export "
                        "(no version entry)");
  }
  torch::NoGradGuard ng;
  auto set = [&](const std::string& name, at::Tensor& dst, bool is_buffer) {
    at::Tensor t;
    if (!ar.try_read(name, t, is_buffer)) throw InvalidArgument(path + ": parameter '" + name + "' is missing");
    if (!t.sizes().equals(dst.sizes())) {
      throw InvalidArgument(path + ": parameter '" + name + "' has another shape than the model's");
    }
    dst.copy_(t);
  };
  for (auto& kv : model.named_parameters()) set(kv.key(), kv.value(), false);
  for (auto& kv : model.named_buffers()) set(kv.key(), kv.value(), true);
  return "network";
}

}  // namespace train
}  // namespace d3flow
