// The sensor mode of a SLAM run, one enum for the SLAM, the evaluator, the service and the CLI (header-only and
// torch-free, so the service's torch-free parts use it too).
#pragma once

#include <string>

#include "common/error.h"

namespace d3flow {
namespace slam {

enum class Mode { kMono, kStereo, kRgbd };

// mono | stereo | rgbd (InvalidArgument naming SlamOptions::mode otherwise).
inline Mode ParseMode(const std::string& s) {
  if (s == "mono") return Mode::kMono;
  if (s == "stereo") return Mode::kStereo;
  if (s == "rgbd") return Mode::kRgbd;
  throw InvalidArgument(OptionError("SlamOptions", "mode", s, "mono | stereo | rgbd"));
}

// "mono" | "stereo" | "rgbd".
inline std::string ToString(Mode m) { return m == Mode::kMono ? "mono" : m == Mode::kStereo ? "stereo" : "rgbd"; }

}  // namespace slam
}  // namespace d3flow
