// Opens what `d3flow eval <dataset>` accepts as data::Sequences: a dataset folder (TartanAir, PointOdyssey, TUM
// RGB-D, EuRoC MAV, KITTI odometry or Virtual KITTI 2 layout, one or many sequences; dataloader/readers.h), an
// HDF5 shard (ground truth through ShardReader::OpenGroundTruth, the counted door), or an in-memory synthetic
// scene "synth:key=value,..." (frames=, width=, height=, dynamic=, static=, seed=, scene=room|street, motion=,
// mono=0|1).
#pragma once

#include <string>
#include <vector>

#include "dataloader/synth.h"

namespace d3flow {
namespace eval {

// kind: "auto" | "tartanair" | "pointodyssey" | "tum" | "euroc" | "kitti" | "vkitti2" | "shard" | "synth". "auto"
// picks shard / synth from the spec, else tries the folder layouts in that order and takes the first that holds a
// sequence. `detected` (optional) gets the kind that was opened. Throws InvalidArgument (bad spec / kind), IoError
// (missing path, no sequences: the message lists what each tried layout looked for).
std::vector<data::Sequence> OpenDataset(const std::string& spec, const std::string& kind = "auto",
                                        std::string* detected = nullptr);

// "synth:..." -> options (InvalidArgument naming the key on a bad value).
data::SynthOptions ParseSynthSpec(const std::string& spec);

// A synthetic scene as a Sequence whose streams share one render per frame (the generator renders every stream
// at once); the last `cache_frames` renders are kept.
data::Sequence SynthSequence(const data::SynthOptions& options, const std::string& name, int cache_frames = 64);

}  // namespace eval
}  // namespace d3flow
