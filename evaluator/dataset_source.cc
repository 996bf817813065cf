// OpenDataset: folders, shards and synthetic specs -> Sequences.
#include "evaluator/dataset_source.h"

#include <filesystem>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>

#include "common/error.h"
#include "dataloader/shard.h"
#include "dataloader/readers.h"

namespace d3flow {
namespace eval {

data::SynthOptions ParseSynthSpec(const std::string& spec) {
  data::SynthOptions o;
  o.width = 320;
  o.height = 240;
  o.num_frames = 60;
  std::string body = spec.rfind("synth", 0) == 0 ? spec.substr(5) : spec;
  if (!body.empty() && body[0] == ':') body = body.substr(1);
  std::stringstream ss(body);
  std::string kv;
  while (std::getline(ss, kv, ',')) {
    if (kv.empty()) continue;
    const auto eq = kv.find('=');
    if (eq == std::string::npos) throw InvalidArgument(OptionError("synth spec", kv, "", "key=value"));
    const std::string k = kv.substr(0, eq), v = kv.substr(eq + 1);
    try {
      if (k == "frames") o.num_frames = std::stoi(v);
      else if (k == "width") o.width = std::stoi(v);
      else if (k == "height") o.height = std::stoi(v);
      else if (k == "dynamic") o.num_dynamic_objects = std::stoi(v);
      else if (k == "static") o.num_static_objects = std::stoi(v);
      else if (k == "seed") o.seed = std::stoull(v);
      else if (k == "motion") o.motion_scale = std::stod(v);
      else if (k == "baseline") o.baseline = std::stod(v);
      else if (k == "threads") o.threads = std::stoi(v);
      else if (k == "mono") o.stereo = v == "0";
      else if (k == "scene") {
        if (v == "room") o.scene = data::SynthOptions::Scene::kRoom;
        else if (v == "street") o.scene = data::SynthOptions::Scene::kStreet;
        else throw InvalidArgument(OptionError("synth spec", "scene", v, "room | street"));
      } else {
        throw InvalidArgument(OptionError("synth spec", k, v,
                                          "one of frames width height dynamic static seed motion baseline threads "
                                          "mono scene"));
      }
    } catch (const std::logic_error&) {
      throw InvalidArgument(OptionError("synth spec", k, v, "a number"));
    }
  }
  o.Validate();
  return o;
}

data::Sequence SynthSequence(const data::SynthOptions& options, const std::string& name, int cache_frames) {
  struct Cache {
    data::SynthScene scene;
    int cap;
    std::mutex mu;
    std::map<int, std::shared_ptr<const data::SynthFrame>> frames;
    std::list<int> order;
    Cache(const data::SynthOptions& o, int c) : scene(o), cap(std::max(2, c)) {}
    std::shared_ptr<const data::SynthFrame> Get(int i) {
      {
        std::lock_guard<std::mutex> l(mu);
        auto it = frames.find(i);
        if (it != frames.end()) return it->second;
      }
      auto f = std::make_shared<const data::SynthFrame>(scene.Render(i));
      std::lock_guard<std::mutex> l(mu);
      if (int(frames.size()) >= cap) {
        frames.erase(order.front());
        order.pop_front();
      }
      if (frames.emplace(i, f).second) order.push_back(i);
      return f;
    }
  };
  auto c = std::make_shared<Cache>(options, cache_frames);
  data::Sequence s = c->scene.AsSequence(name);
  s.load_left = [c](int i) { return c->Get(i)->left; };
  if (options.stereo) s.load_right = [c](int i) { return c->Get(i)->right; };
  s.load_depth = [c](int i) { return c->Get(i)->depth; };
  s.load_flow = [c](int i) { return c->Get(i)->flow; };
  s.load_dynamic_mask = [c](int i) { return c->Get(i)->dynamic_mask; };
  s.load_object_mask = [c](int i) { return c->Get(i)->instance; };
  return s;
}

namespace {

std::vector<data::Sequence> OpenShard(const std::string& path) {
  auto reader = std::make_shared<data::ShardReader>(path);
  std::vector<data::Sequence> out;
  for (size_t k = 0; k < reader->sequences().size(); ++k) {
    const auto& info = reader->sequences()[k];
    const int si = int(k);
    data::Sequence s;
    s.name = info.name;
    s.source_path = path;
    s.num_frames = info.num_frames;
    s.width = info.width;
    s.height = info.height;
    s.intrinsics = info.intrinsics;
    s.timestamps = info.timestamps;
    s.baseline = info.baseline;
    s.load_left = [reader, si](int i) { return reader->ReadFrame(si, i).image; };
    if (info.has_right) s.load_right = [reader, si](int i) { return reader->ReadFrame(si, i).image_right; };
    if (info.has_ground_truth) {
      auto gt = std::make_shared<data::ShardGroundTruth>(reader->OpenGroundTruth(si));
      if (gt->has_poses()) s.gt_poses = gt->Poses();
      if (gt->has_depth()) s.load_depth = [gt, reader](int i) { return gt->Depth(i); };
      if (gt->has_flow()) s.load_flow = [gt, reader](int i) { return gt->Flow(i); };
      if (gt->has_dynamic_mask()) s.load_dynamic_mask = [gt, reader](int i) { return gt->DynamicMask(i); };
    }
    out.push_back(std::move(s));
  }
  return out;
}

}  // namespace

std::vector<data::Sequence> OpenDataset(const std::string& spec, const std::string& kind, std::string* detected) {
  if (kind == "synth" || spec.rfind("synth", 0) == 0) {
    if (detected) *detected = "synth";
    data::SynthOptions o = ParseSynthSpec(spec);
    std::ostringstream name;
    name << "synth_seed" << o.seed << (o.num_dynamic_objects ? "_dynamic" : "_static");
    return {SynthSequence(o, name.str())};
  }
  namespace fs = std::filesystem;
  if (!fs::exists(spec)) throw IoError(spec, "no such file or folder");
  const std::string ext = fs::path(spec).extension().string();
  if (kind == "shard" || (kind == "auto" && (ext == ".h5" || ext == ".hdf5"))) {
    if (detected) *detected = "shard";
    return OpenShard(spec);
  }
  const data::FoundSequences found = data::FindSequencesOfAnyKind(spec, kind);
  if (detected) *detected = data::DatasetKindName(found.kind);
  std::vector<data::Sequence> out;
  for (const auto& d : found.dirs) out.push_back(data::ReadSequence(found.kind, d.path, d.name));
  return out;
}

}  // namespace eval
}  // namespace d3flow
