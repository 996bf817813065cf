// Flags shared by `d3flow train`, `overfit` and `bench-train`: the objective's weights, the model's initialisation
// and the clip's initial translation, and the WxH crop parser -- one definition, so the three commands agree.
#pragma once

#include <CLI/CLI.hpp>

#include <cstdio>
#include <string>

#include "common/error.h"
#include "core/losses/losses.h"
#include "trainer/data.h"
#include "trainer/model.h"

namespace d3flow {
namespace cli {

// "WxH" -> (w, h); InvalidArgument naming the flag.
inline void ParseCrop(const std::string& flag, const std::string& s, int* w, int* h) {
  char x = 0;
  if (std::sscanf(s.c_str(), "%d%c%d", w, &x, h) != 3 || x != 'x') {
    throw InvalidArgument(flag + " '" + s + "': expected WxH, e.g. 224x160");
  }
}

inline train::ClipOptions::InitTranslation ParseInitTranslation(const std::string& s) {
  if (s == "unit") return train::ClipOptions::InitTranslation::kUnit;
  if (s == "identity") return train::ClipOptions::InitTranslation::kIdentity;
  return train::ClipOptions::InitTranslation::kPairFlow;
}

inline void AddObjectiveFlags(CLI::App* cmd, losses::LossOptions* l, train::ModelOptions* m,
                              std::string* init_translation) {
  cmd->add_option("--w-geo", l->w_geo, "lambda_1 (geometry photometric)");
  cmd->add_option("--w-flow", l->w_flow, "lambda_2 (flow photometric)");
  cmd->add_option("--w-prior", l->w_prior, "lambda_3 (prior mask)");
  cmd->add_option("--w-art", l->w_art, "lambda_4 (artificial mask)");
  cmd->add_option("--art-threshold", l->art_threshold_px,
                  "mu of M_art = [|F_d| <= mu], px of the estimates' (image) resolution");
  cmd->add_option_function<std::string>(
      "--art-source", [l](const std::string& s) { l->art_source = losses::ParseArtSource(s); },
      "Residual M_art thresholds: flow = |F_d| (the paper), target = |T - F_s| between the update's target "
      "correspondences and the DBA's static flow (not in the paper)");
  cmd->add_option("--art-median-factor", l->art_median_factor,
                  "M_art threshold max(mu, factor x the edge's median residual); 0 = mu alone");
  cmd->add_option("--w-dyn", l->w_dyn, "L1 prior on the dynamic flow (not in the paper; 0 = off)");
  cmd->add_option("--w-target", l->w_target,
                  "Flow photometric loss on the update's target correspondences, a gradient for the matching that "
                  "bypasses the DBA (not in the paper; 0 = off)");
  cmd->add_option("--mask-logit-init", m->initial_mask_logit, "D3FlowNet: mask logits at iteration 0");
  cmd->add_flag("!--random-dynamic-heads", m->zero_init_dynamic_heads,
                "Random (not zero) last layers of the F_d / mask heads at initialisation");
  cmd->add_flag("!--art-from-induced-flow", m->art_from_dynamic_flow,
                "M_art from F_o vs the flow induced by the upsampled depth (before), not from the network's F_d");
  cmd->add_option("--ba-fixed-frames", m->ba_fixed_frames,
                  "Leading frames the training DBA holds fixed (2: DROID; 1: frame 1 leaves its epipolar init)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--init-translation", *init_translation,
                  "Frame 1's initial |t|: flow (pair flow / fx, default) | unit (paper text) | identity (no "
                  "epipolar pose: every frame starts at frame 0's pose, as the SLAM starts; use with "
                  "--ba-fixed-frames 1)")
      ->check(CLI::IsMember({"flow", "unit", "identity"}));
}

}  // namespace cli
}  // namespace d3flow
