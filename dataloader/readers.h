// Dataset readers: TartanAir and PointOdyssey folders -> Sequence in our conventions (OpenCV axes, T_cw).
// Open-time checks (layout, counts, pose files) throw at once; frames decode lazily and throw IoError naming the
// file (missing, undecodable, wrong dtype or size).
#pragma once

#include <string>
#include <vector>

#include "dataloader/sequence.h"
#include "dataloader/synth_io.h"

namespace d3flow {
namespace data {

// TartanAir sequence folder (…/P000): image_left/%06d_left.png, optional image_right/, depth_left/*.npy (float32),
// pose_left.txt (camera in world, NED; converted to T_cw in OpenCV axes by conjugation with P).
// Intrinsics fx = 320 W/640, fy = 320 H/480, cx = W/2, cy = H/2 (TartanAir's 640x480 camera scaled to the image);
// baseline 0.25 m; timestamps t / 10 s. Extra files of our generator are used when present (flow/, seg_left/,
// dynamic_left/, d3flow_synth.txt).
Sequence ReadTartanAir(const std::string& dir, const std::string& name = "");

// PointOdyssey sequence folder: rgbs/rgb_%05d.jpg|png, depths/depth_%05d.png (uint16, m = v/65535*1000),
// masks/mask_%05d.png, anno.npz (or annotations.npz) with intrinsics (T,3,3) and extrinsics (T,4,4 world->camera,
// taken as OpenCV-axes T_cw -- verified on our generator's output). Timestamps t / 30 s. Extra files of our
// generator: flows/, dynamics/, rgbs_right/ + d3flow_synth.txt (baseline).
Sequence ReadPointOdyssey(const std::string& dir, const std::string& name = "");

// Plain image folder (e.g. a DAVIS video, JPEGImages/480p/<video>/): every *.jpg / *.jpeg / *.png directly in
// `dir`, sorted by file name, all of one size; no poses, no depth. Intrinsics are a guess (unknown camera):
// fx = fy = focal_factor * W, principal point at the image centre ((W-1)/2, (H-1)/2 in pixel-centre coordinates);
// timestamps t / fps. Self-supervised training only needs a rough K; do not evaluate poses with it.
struct ImageFolderOptions {
  double focal_factor = 0.9;
  double fps = 30.0;
};
Sequence ReadImageFolder(const std::string& dir, const std::string& name = "", const ImageFolderOptions& options = {});

Sequence ReadSequence(DatasetKind kind, const std::string& dir, const std::string& name = "");

// Sequence folders under `root` (root itself if it is one), sorted; names are the relative paths with '/' -> '_'.
// kImageFolder: folders holding >= 2 images directly.
// Throws IoError when root does not exist or holds no sequence.
struct SequenceDir {
  std::string path;
  std::string name;
};
std::vector<SequenceDir> FindSequences(DatasetKind kind, const std::string& root);

// The sequences under `root` in the first layout that has any: `kind` names one layout ("tartanair", "tum", ...)
// or is "auto" (TartanAir, PointOdyssey, TUM RGB-D, EuRoC, KITTI, VKITTI2, in that order). Throws IoError naming
// what each tried layout looked for when none holds a sequence, InvalidArgument for an unknown kind.
struct FoundSequences {
  DatasetKind kind;
  std::vector<SequenceDir> dirs;
};
FoundSequences FindSequencesOfAnyKind(const std::string& root, const std::string& kind = "auto");

}  // namespace data
}  // namespace d3flow
