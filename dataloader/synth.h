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
  enum class Scene { kRoom, kStreet };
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
  // Throws InvalidArgument naming the field and the violated constraint.
  void Validate() const;
};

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
  int num_objects() const { return int(objects_.size()); }
  bool ObjectIsDynamic(int k) const { return objects_[size_t(k)].dynamic; }
  Eigen::Isometry3d ObjectPose(int k, int t) const;  // T_wo: object -> world at frame t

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
  void Shade(const Hit& h, double footprint, uint8_t* rgb) const;
  void RenderRgb(const Eigen::Isometry3d& T_cw, const std::vector<Eigen::Isometry3d>& T_ow, ImageU8* out,
                 SynthFrame* full, int t) const;

  SynthOptions opt_;
  Intrinsics K_;
  Eigen::Vector3d env_lo_, env_hi_;  // environment box (camera inside)
  uint64_t env_seed_ = 0;
  std::vector<Box> objects_;
  // Camera trajectory parameters.
  Eigen::Vector3d c0_, c_amp_, c_freq_, c_phase_, c_vel_;
  Eigen::Vector3d r_amp_, r_freq_, r_phase_;
  double yaw0_ = 0;
};

}  // namespace data
}  // namespace d3flow
