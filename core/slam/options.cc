// SlamOptions validation, presets (DROID's public defaults) and enum parsing.
#include "core/slam/options.h"

#include <cmath>

#include "common/error.h"

namespace d3flow {
namespace slam {

Preset ParsePreset(const std::string& s) {
  if (s == "demo") return Preset::kDemo;
  if (s == "tum") return Preset::kTum;
  if (s == "euroc") return Preset::kEuroc;
  if (s == "tartanair") return Preset::kTartanAir;
  if (s == "eth3d") return Preset::kEth3d;
  throw InvalidArgument(OptionError("preset", "name", s, "demo | tum | euroc | tartanair | eth3d"));
}
std::string ToString(Preset p) {
  switch (p) {
    case Preset::kDemo: return "demo";
    case Preset::kTum: return "tum";
    case Preset::kEuroc: return "euroc";
    case Preset::kTartanAir: return "tartanair";
    case Preset::kEth3d: return "eth3d";
  }
  return "?";
}

namespace {
std::string Str(double v) {
  std::string s = std::to_string(v);
  return s;
}
}  // namespace

#define SLAM_CHECK(cond, field, value) D3FLOW_CHECK_OPTION(cond, "SlamOptions", field, Str(value))

void SlamOptions::Validate() const {
  SLAM_CHECK(std::isfinite(filter_thresh) && filter_thresh > 0, "filter_thresh", filter_thresh);
  SLAM_CHECK(warmup >= 3, "warmup", warmup);
  SLAM_CHECK(beta >= 0 && beta <= 1, "beta", beta);
  SLAM_CHECK(std::isfinite(motion_damping) && motion_damping >= 0 && motion_damping <= 1, "motion_damping",
             motion_damping);
  SLAM_CHECK(std::isfinite(keyframe_thresh) && keyframe_thresh >= 0, "keyframe_thresh", keyframe_thresh);
  SLAM_CHECK(std::isfinite(frontend_thresh) && frontend_thresh > 0, "frontend_thresh", frontend_thresh);
  SLAM_CHECK(frontend_window >= 1, "frontend_window", frontend_window);
  SLAM_CHECK(frontend_radius >= 0, "frontend_radius", frontend_radius);
  SLAM_CHECK(frontend_nms >= 0, "frontend_nms", frontend_nms);
  SLAM_CHECK(frontend_max_age >= 1, "frontend_max_age", frontend_max_age);
  SLAM_CHECK(frontend_iters1 >= 1, "frontend_iters1", frontend_iters1);
  SLAM_CHECK(frontend_iters2 >= 0, "frontend_iters2", frontend_iters2);
  SLAM_CHECK(ba_steps >= 1, "ba_steps", ba_steps);
  SLAM_CHECK(frontend_lm >= 0 && frontend_ep >= 0, "frontend_lm/frontend_ep", frontend_lm);
  SLAM_CHECK(std::isfinite(backend_thresh) && backend_thresh > 0, "backend_thresh", backend_thresh);
  SLAM_CHECK(backend_radius >= 0, "backend_radius", backend_radius);
  SLAM_CHECK(backend_nms >= 0, "backend_nms", backend_nms);
  SLAM_CHECK(backend_steps1 >= 0 && backend_steps2 >= 0, "backend_steps1/backend_steps2", backend_steps1);
  SLAM_CHECK(backend_chunk >= 1, "backend_chunk", backend_chunk);
  SLAM_CHECK(backend_lm >= 0 && backend_ep >= 0, "backend_lm/backend_ep", backend_lm);
  SLAM_CHECK(filler_batch >= 1, "filler_batch", filler_batch);
  SLAM_CHECK(filler_iters >= 1, "filler_iters", filler_iters);
  SLAM_CHECK(filler_cache_mb >= 0, "filler_cache_mb", filler_cache_mb);
  SLAM_CHECK(filter_iters >= 1, "filter_iters", filter_iters);
  SLAM_CHECK(operator_edge_chunk >= 0, "operator_edge_chunk", operator_edge_chunk);
  SLAM_CHECK(operator_edge_pixels >= 0, "operator_edge_pixels", operator_edge_pixels);
  SLAM_CHECK(std::isfinite(filler_info_thresh) && filler_info_thresh >= 0, "filler_info_thresh", filler_info_thresh);
  SLAM_CHECK(max_keyframes >= frontend_window + 8 && max_keyframes >= warmup + 8, "max_keyframes", max_keyframes);
  if (mode == Mode::kStereo) {
    D3FLOW_CHECK_OPTION(std::isfinite(baseline) && baseline > 0, "SlamOptions", "baseline (stereo mode)",
                        Str(baseline));
  }
  SLAM_CHECK(std::isfinite(depth_weight) && depth_weight > 0, "depth_weight", depth_weight);
  SLAM_CHECK(device == "cpu" || device.rfind("cuda", 0) == 0, "device", 0);
  if (amp != "off" && amp != "fp16" && amp != "bf16")
    throw InvalidArgument(OptionError("SlamOptions", "amp", amp, "off | fp16 | bf16"));
  if (amp == "fp16" && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "amp", amp,
                                      "fp16 needs a CUDA device (device = " + device + "): use bf16 or off on the CPU"));
  if (net_dtype != "auto" && net_dtype != "float32" && net_dtype != "float16" && net_dtype != "bfloat16")
    throw InvalidArgument(OptionError("SlamOptions", "net_dtype", net_dtype, "auto | float32 | float16 | bfloat16"));
  if (net_dtype == "float16" && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "net_dtype", net_dtype,
                                      "float16 convolutions need a CUDA device (device = " + device +
                                          "): use bfloat16 or float32 on the CPU"));
  if (net_dtype != "auto" && net_dtype != "float32" && amp != "off")
    throw InvalidArgument(OptionError("SlamOptions", "net_dtype", net_dtype,
                                      "a network dtype other than float32 excludes autocast (amp = " + amp +
                                          "): use one of the two"));
  if (channels_last && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "channels_last", "true",
                                      "the channels-last layout is for cuDNN (device = " + device +
                                          "): use --channels-last off on the CPU"));
  if (cuda_graphs && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "cuda_graphs", "true",
                                      "CUDA graphs need a CUDA device (device = " + device +
                                          "): use --cuda-graphs off on the CPU"));
  if (encoder_graphs != "auto" && encoder_graphs != "on" && encoder_graphs != "off")
    throw InvalidArgument(OptionError("SlamOptions", "encoder_graphs", encoder_graphs, "auto | on | off"));
  if (encoder_graphs == "on" && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "encoder_graphs", "on",
                                      "CUDA graphs need a CUDA device (device = " + device +
                                          "): use --encoder-graphs off on the CPU"));
  if (cudnn_benchmark && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "cudnn_benchmark", "true",
                                      "cuDNN's autotuner needs a CUDA device (device = " + device +
                                          "): use --cudnn-benchmark off on the CPU"));
  if (ba_graphs && device.rfind("cuda", 0) != 0)
    throw InvalidArgument(OptionError("SlamOptions", "ba_graphs", "true",
                                      "CUDA graphs need a CUDA device (device = " + device +
                                          "): use --ba-graphs off on the CPU"));
  if (frontend_corr != "auto" && frontend_corr != "alt" && frontend_corr != "volume" && frontend_corr != "hybrid")
    throw InvalidArgument(OptionError("SlamOptions", "frontend_corr", frontend_corr, "auto | alt | volume | hybrid"));
  SLAM_CHECK(height >= 0 && height % 8 == 0, "height", height);
  SLAM_CHECK(width >= 0 && width % 8 == 0, "width", width);
}

void ApplyPreset(Preset p, SlamOptions* o) {
  // beta, filter_thresh, warmup, keyframe_thresh, frontend thresh/window/radius/nms, backend thresh/radius/nms.
  struct Row {
    double beta, filter, warmup, kf, fth, fwin, frad, fnms, bth, brad, bnms;
  };
  Row r{};
  switch (p) {
    case Preset::kDemo: r = {0.3, 2.4, 8, 4.0, 16, 25, 2, 1, 22, 2, 3}; break;
    case Preset::kTum: r = {0.6, 1.75, 12, 2.25, 12, 25, 2, 1, 15, 2, 3}; break;
    case Preset::kEuroc: r = {0.3, 2.4, 15, 3.5, 17.5, 20, 2, 1, 24, 2, 2}; break;
    case Preset::kTartanAir: r = {0.3, 2.5, 12, 3.0, 15, 20, 1, 1, 20, 2, 3}; break;
    case Preset::kEth3d: r = {0.5, 2.0, 8, 3.5, 16, 20, 2, 1, 22, 2, 3}; break;
  }
  o->beta = r.beta;
  o->filter_thresh = r.filter;
  o->warmup = int64_t(r.warmup);
  o->keyframe_thresh = r.kf;
  o->frontend_thresh = r.fth;
  o->frontend_window = int64_t(r.fwin);
  o->frontend_radius = int64_t(r.frad);
  o->frontend_nms = int64_t(r.fnms);
  o->backend_thresh = r.bth;
  o->backend_radius = int64_t(r.brad);
  o->backend_nms = int64_t(r.bnms);
}

void PresetResolution(Preset p, int64_t h0, int64_t w0, int64_t* h, int64_t* w) {
  switch (p) {
    case Preset::kTum: *h = 240; *w = 320; return;
    case Preset::kEuroc: *h = 320; *w = 512; return;
    case Preset::kTartanAir: *h = 384; *w = 512; return;
    default: break;
  }
  const double s = std::sqrt(384.0 * 512.0 / double(std::max<int64_t>(1, h0 * w0)));
  *h = std::max<int64_t>(8, int64_t(std::lround(h0 * s / 8.0)) * 8);
  *w = std::max<int64_t>(8, int64_t(std::lround(w0 * s / 8.0)) * 8);
}

std::string SlamOptions::ResolvedNetDtype() const {
  if (net_dtype != "auto") return net_dtype;
  return device.rfind("cuda", 0) == 0 && amp == "off" ? "float16" : "float32";
}

bool SlamOptions::ResolvedEncoderGraphs() const {
  if (encoder_graphs != "auto") return encoder_graphs == "on";
  return device.rfind("cuda", 0) == 0 && amp == "off";
}

namespace {
// float32 bytes of the volume pyramid's levels first..levels-1 for one edge on the 1/8 grid h8 x w8.
int64_t VolumeLevelsBytes(int64_t h8, int64_t w8, int64_t first, int64_t levels) {
  int64_t cells = 0;
  for (int64_t l = first; l < levels; ++l) cells += (h8 >> l) * (w8 >> l);
  return h8 * w8 * cells * int64_t(sizeof(float));
}
}  // namespace

int64_t FrontendVolumeBytesPerEdge(int64_t h8, int64_t w8, int64_t levels) {
  return VolumeLevelsBytes(h8, w8, 0, levels);
}

int64_t FrontendHybridBytesPerEdge(int64_t h8, int64_t w8, int64_t levels) {
  return VolumeLevelsBytes(h8, w8, 1, levels);
}

bool SlamOptions::FrontendCorrVolume(int64_t h8, int64_t w8) const { return ResolvedFrontendCorr(h8, w8) == "volume"; }

std::string SlamOptions::ResolvedFrontendCorr(int64_t h8, int64_t w8) const {
  if (frontend_corr != "auto") return frontend_corr;
  return FrontendVolumeBytesPerEdge(h8, w8) <= kAutoVolumeMaxBytesPerEdge ? "volume" : "alt";
}

}  // namespace slam
}  // namespace d3flow
