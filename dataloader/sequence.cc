// Sequence accessors with range checks.
#include "dataloader/sequence.h"

#include "common/error.h"

namespace d3flow {
namespace data {

namespace {
void CheckIndex(const Sequence& s, int i, int limit, const char* what) {
  if (i < 0 || i >= limit)
    throw InvalidArgument("sequence '" + s.name + "': " + what + " index " + std::to_string(i) + " out of range [0, " +
                          std::to_string(limit) + ")");
}
template <typename F>
void CheckStream(const Sequence& s, const F& f, const char* what) {
  if (!f) throw InvalidArgument("sequence '" + s.name + "' (" + s.source_path + ") has no " + what);
}
}  // namespace

ImageU8 Sequence::Left(int i) const {
  CheckIndex(*this, i, num_frames, "frame");
  CheckStream(*this, load_left, "left images");
  return load_left(i);
}
ImageU8 Sequence::Right(int i) const {
  CheckIndex(*this, i, num_frames, "frame");
  CheckStream(*this, load_right, "right images");
  return load_right(i);
}
ImageF32 Sequence::Depth(int i) const {
  CheckIndex(*this, i, num_frames, "frame");
  CheckStream(*this, load_depth, "ground-truth depth");
  return load_depth(i);
}
ImageF32 Sequence::Flow(int i) const {
  CheckIndex(*this, i, num_frames - 1, "flow");
  CheckStream(*this, load_flow, "ground-truth flow");
  return load_flow(i);
}
ImageU8 Sequence::DynamicMask(int i) const {
  CheckIndex(*this, i, num_frames, "frame");
  CheckStream(*this, load_dynamic_mask, "ground-truth dynamic mask");
  return load_dynamic_mask(i);
}
ImageU8 Sequence::ObjectMask(int i) const {
  CheckIndex(*this, i, num_frames, "frame");
  CheckStream(*this, load_object_mask, "object mask");
  return load_object_mask(i);
}

void Sequence::Validate() const {
  auto fail = [&](const std::string& field, const std::string& c) {
    throw InvalidArgument("sequence '" + name + "' (" + source_path + "): " + field + " " + c);
  };
  if (num_frames <= 0) fail("num_frames", "must be > 0");
  if (width <= 0 || height <= 0) fail("width/height", "must be > 0");
  if (int(intrinsics.size()) != num_frames) fail("intrinsics", "must have num_frames entries");
  if (int(timestamps.size()) != num_frames) fail("timestamps", "must have num_frames entries");
  if (!gt_poses.empty() && int(gt_poses.size()) != num_frames) fail("gt_poses", "must have num_frames entries");
  for (const auto& k : intrinsics)
    if (!(k.fx > 0 && k.fy > 0)) fail("intrinsics", "fx, fy must be > 0");
  if (!load_left) fail("load_left", "must be set");
  if (load_right && !(baseline > 0)) fail("baseline", "must be > 0 for stereo");
}

}  // namespace data
}  // namespace d3flow
