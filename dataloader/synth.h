// Procedural synthetic scenes with exact ground truth: textured rooms/streets (boxes of planes) with static and
// independently moving rigid boxes, seen by a camera on a smooth 6-DoF trajectory; CPU ray casting.
//
// Conventions: OpenCV camera axes, T_cw = world -> camera, pixel (u, v) is the centre of column u / row v
// (the ray through pixel u hits x_c/z_c = (u - cx) / fx). Depth = camera z in metres. Forward flow of frame t
// maps each pixel's surface point to frame t+1: static surfaces by the camera motion, object surfaces by the
// object's own rigid motion T_wo(t+1) T_wo(t)^-1 as well (occlusion at t+1 is not accounted for).
// Deterministic: every random choice comes from a 64-bit counter hash of `seed` (no std:: distributions), so the
// same options give the same bytes on every platform and thread count.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "dataloader/image.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace data {

struct SynthOptions {
  enum class Scene { kRoom, kStreet, kOutdoor };
  // Camera path: kDefault = today's smooth 6-DoF sinusoids (forward drive in streets); kForward = driving/walking
  // straight ahead with little rotation; kHandheld = slow drift plus high-frequency shake; kRotation = mostly
  // rotation (large yaw/pitch sweeps, a few cm of translation).
  enum class Motion { kDefault, kForward, kHandheld, kRotation };
  Scene scene = Scene::kRoom;
  int width = 320;
  int height = 240;
  int num_frames = 30;
  int num_static_objects = 4;
  int num_dynamic_objects = 0;
  uint64_t seed = 0;
  bool stereo = true;
  double baseline = 0.25;       // metres (TartanAir's)
  double motion_scale = 1.0;    // scales camera speed (translation and rotation per frame)
  double fps = 10.0;            // timestamps = t / fps
  int threads = 1;              // rendering threads (results do not depend on it)
  // ---- diversity (the defaults reproduce the generator's original bytes exactly; tested) ----
  Motion motion = Motion::kDefault;
  double focal_scale = 1.0;     // fx, fy = TartanAir's rule times this (cx, cy stay at the centre)
  // Lighting over the sequence (images only; ground truth is geometry): global gain
  // g(t) = exp(exposure_drift (t/(N-1) - 1/2)) (1 + exposure_amp sin(2 pi t / P + phi)), P drawn in [20, 60] frames,
  // times a moving point light (ambient + 1/(1 + d^2/r^2) falloff) when moving_light.
  double exposure_amp = 0;
  double exposure_drift = 0;
  bool moving_light = false;
  // Motion blur: images = mean of blur_samples renders at times t + (k/(S-1) - 1/2) shutter, k = 0..S-1
  // (S odd; 1 = off). Ground truth (depth, flow, masks, poses) stays that of the frame's centre time t.
  int blur_samples = 1;
  double shutter = 0.5;         // fraction of the frame interval the shutter is open
  // Per-mover size and speed factors, drawn uniformly in [lo, hi] for each dynamic box.
  double mover_size_lo = 1, mover_size_hi = 1;
  double mover_speed_lo = 1, mover_speed_hi = 1;
  bool texture_variety = false;  // per-surface texture style: noise+tiles, stripes, checker, weak, fine grain
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

// `--preset diverse`: every diversity option (scene, motion type, focal length, lighting, blur, 0-6 movers of
// varied size and speed, textures, speed) drawn from `seed`, deterministically; size, frames, stereo, threads and
// the seed itself come from `base`.
SynthOptions RandomizeSynthOptions(const SynthOptions& base, uint64_t seed);
// `--preset driving`: RandomizeSynthOptions's draws, then a street (70 %) or open outdoor (30 %) scene driven
// straight ahead (Motion::kForward) with motion_scale 1.0-2.2, i.e. 0.35-1.5 m per frame in streets -- the
// per-frame motion of a car at 10 Hz (KITTI: ~1.2 m), which the diverse preset reaches in a few sequences only --
// and focal_scale 0.9-1.4 (KITTI's fx / W ~ 0.58 at any size; the default rule gives 0.5).
SynthOptions RandomizeDrivingOptions(const SynthOptions& base, uint64_t seed);
std::string SynthSceneName(SynthOptions::Scene s);      // "room" | "street" | "outdoor"
std::string SynthMotionName(SynthOptions::Motion m);    // "default" | "forward" | "handheld" | "rotation"
SynthOptions::Scene ParseSynthScene(const std::string& s);    // InvalidArgument otherwise
SynthOptions::Motion ParseSynthMotion(const std::string& s);  // InvalidArgument otherwise

// One rendered frame. flow is empty for the last frame.
struct SynthFrame {
  ImageU8 left;          // [H,W,3] RGB
  ImageU8 right;         // [H,W,3] RGB (empty when !stereo)
  ImageF32 depth;        // [H,W,1] z in metres
  ImageU8 instance;      // [H,W,1] 0 = room/street surfaces, k+1 = object k
  ImageU8 dynamic_mask;  // [H,W,1] 1 = static, 0 = dynamic
  ImageF32 flow;         // [H,W,2] forward flow t -> t+1 in px
};

class SynthScene {
 public:
  explicit SynthScene(const SynthOptions& options);

  const SynthOptions& options() const { return opt_; }
  // TartanAir's rule scaled to the image: fx = 320 W/640, fy = 320 H/480, cx = W/2, cy = H/2.
  Intrinsics intrinsics() const { return K_; }
  Eigen::Isometry3d CameraPose(int t) const;       // T_cw of the left camera
  Eigen::Isometry3d RightCameraPose(int t) const;  // T_cw of the right camera (x shifted by baseline)
  Eigen::Isometry3d CameraPoseAt(double t) const;  // at a fractional frame time (motion blur sub-frames)
  // Global lighting gain of frame time t at world point X (1 without lighting options).
  double LightGain(double t, const Eigen::Vector3d& X_w) const;
  int num_objects() const { return int(objects_.size()); }
  bool ObjectIsDynamic(int k) const { return objects_[size_t(k)].dynamic; }
  Eigen::Isometry3d ObjectPose(int k, int t) const;  // T_wo: object -> world at frame t
  Eigen::Isometry3d ObjectPoseAt(int k, double t) const;

  SynthFrame Render(int t) const;
  // All frames as a Sequence (renders on demand, caches nothing).
  Sequence AsSequence(const std::string& name) const;

 private:
  struct Box {
    Eigen::Vector3d half;  // half extents in the object frame
    bool dynamic = false;
    // Static pose or motion parameters: T_wo(t) = [R(axis, w t) R0 | p0 + v t + a sin(f t)].
    Eigen::Vector3d p0, v, a;
    Eigen::Matrix3d R0;
    Eigen::Vector3d axis;
    double w = 0, f = 0;
    uint64_t tex_seed = 0;
  };
  struct Hit {
    double s;     // ray parameter = camera z
    int object;   // -1 = environment
    int face;     // 0..5 (axis * 2 + (positive side))
    Eigen::Vector3d p_local;  // hit point in the object (or environment) frame
  };
  Hit Cast(const Eigen::Vector3d& o_w, const Eigen::Vector3d& d_w, const std::vector<Eigen::Isometry3d>& T_ow,
           const Eigen::Vector3d* excl = nullptr) const;
  Eigen::Vector3d ShadeColor(const Hit& h, double footprint) const;
  void Shade(const Hit& h, double footprint, uint8_t* rgb, double gain = 1.0) const;
  // Shades every pixel into `out` (or adds colour x 255 into `accum`, [H*W*3]) at frame time `time`; `full`
  // (centre time t only) receives depth, instance, dynamic mask and flow.
  void RenderRgb(const Eigen::Isometry3d& T_cw, const std::vector<Eigen::Isometry3d>& T_ow, ImageU8* out,
                 SynthFrame* full, int t, double time, std::vector<double>* accum) const;

  SynthOptions opt_;
  Intrinsics K_;
  Eigen::Vector3d env_lo_, env_hi_;  // environment box (camera inside)
  uint64_t env_seed_ = 0;
  std::vector<Box> objects_;
  // Camera trajectory parameters.
  Eigen::Vector3d c0_, c_amp_, c_freq_, c_phase_, c_vel_;
  Eigen::Vector3d r_amp_, r_freq_, r_phase_;
  double yaw0_ = 0;
  // Diversity extras (zero / off for the default options, which then take the original code paths).
  bool shake_ = false;                                     // handheld jitter terms
  Eigen::Vector3d j_amp_, j_freq_, j_phase_, jr_amp_, jr_freq_, jr_phase_;
  double yaw_rate_ = 0;                                    // rad per frame (rotation-heavy paths)
  bool lighting_ = false;
  double exp_period_ = 40, exp_phase_ = 0;
  Eigen::Vector3d light_p0_, light_v_;
  double light_r_ = 3;
};

}  // namespace data
}  // namespace d3flow
