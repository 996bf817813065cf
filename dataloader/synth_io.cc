// Dataset-layout writers for synthetic scenes (PNG/JPEG encoding through dataloader/image_io.h).
#include "dataloader/synth_io.h"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/image_io.h"
#include "dataloader/npy.h"

namespace d3flow {
namespace data {

namespace {

void WriteImage(const std::string& path, const ImageU8& img, int jpeg_quality = 0) {
  WriteImageFile(path, img, jpeg_quality);
}

std::string PoseLine(const geo::Pose7& p) {
  char buf[512];
  std::snprintf(buf, sizeof(buf), "%.9e %.9e %.9e %.9e %.9e %.9e %.9e\n", p[0], p[1], p[2], p[3], p[4], p[5], p[6]);
  return buf;
}

// Camera-in-world in TartanAir's NED axes from our T_cw (OpenCV): T_wc_ned = P^T T_wc_cv P.
geo::Pose7 ToTartanAirPose(const Eigen::Isometry3d& T_cw) {
  const Eigen::Matrix3d P = geo::NedToCv();
  const Eigen::Isometry3d T_wc = T_cw.inverse();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = P.transpose() * T_wc.linear() * P;
  T.translation() = P.transpose() * T_wc.translation();
  return geo::PoseToVec7(T);
}

std::string Metadata(const SynthScene& scene, DatasetKind layout) {
  const auto& o = scene.options();
  const auto K = scene.intrinsics();
  std::ostringstream s;
  s.precision(17);
  s << "generator=d3flow synth\nlayout=" << DatasetKindName(layout) << "\nseed=" << o.seed
    << "\nscene=" << SynthSceneName(o.scene) << "\nwidth=" << o.width
    << "\nheight=" << o.height << "\nnum_frames=" << o.num_frames << "\nfx=" << K.fx << "\nfy=" << K.fy
    << "\ncx=" << K.cx << "\ncy=" << K.cy << "\nfps=" << o.fps << "\nstereo=" << (o.stereo ? 1 : 0)
    << "\nbaseline=" << (o.stereo ? o.baseline : 0.0) << "\nnum_objects=" << scene.num_objects() << "\ndynamic_ids=";
  bool first = true;
  for (int k = 0; k < scene.num_objects(); ++k)
    if (scene.ObjectIsDynamic(k)) {
      s << (first ? "" : ",") << k + 1;
      first = false;
    }
  s << "\n";
  // Diversity options, only when not at their defaults (default metadata keeps its bytes).
  const SynthOptions d;
  if (o.motion != d.motion) s << "motion=" << SynthMotionName(o.motion) << "\n";
  if (o.focal_scale != d.focal_scale) s << "focal_scale=" << o.focal_scale << "\n";
  if (o.exposure_amp != d.exposure_amp) s << "exposure_amp=" << o.exposure_amp << "\n";
  if (o.exposure_drift != d.exposure_drift) s << "exposure_drift=" << o.exposure_drift << "\n";
  if (o.moving_light) s << "moving_light=1\n";
  if (o.blur_samples != d.blur_samples) s << "blur_samples=" << o.blur_samples << "\nshutter=" << o.shutter << "\n";
  if (o.mover_size_lo != d.mover_size_lo || o.mover_size_hi != d.mover_size_hi)
    s << "mover_size=" << o.mover_size_lo << "," << o.mover_size_hi << "\n";
  if (o.mover_speed_lo != d.mover_speed_lo || o.mover_speed_hi != d.mover_speed_hi)
    s << "mover_speed=" << o.mover_speed_lo << "," << o.mover_speed_hi << "\n";
  if (o.texture_variety) s << "texture_variety=1\n";
  if (o.motion_scale != d.motion_scale) s << "motion_scale=" << o.motion_scale << "\n";
  return s.str();
}

ImageU8 DynamicToVisible(const ImageU8& m) {  // 255 = dynamic, 0 = static (on disk)
  ImageU8 out(m.width, m.height, 1);
  for (size_t i = 0; i < m.size(); ++i) out.data[i] = m.data[i] ? 0 : 255;
  return out;
}

}  // namespace

void WriteSynthDataset(const SynthScene& scene, const std::string& dir, const SynthWriteOptions& w) {
  if (w.layout != DatasetKind::kTartanAir && w.layout != DatasetKind::kPointOdyssey) {
    throw InvalidArgument("synth: layout '" + DatasetKindName(w.layout) +
                          "' is a real dataset; the generator writes tartanair or pointodyssey");
  }
  const auto& o = scene.options();
  const int N = o.num_frames, W = o.width, H = o.height;
  MakeDirs(dir);
  const std::string d = dir + "/";
  if (w.layout == DatasetKind::kTartanAir) {
    for (auto sub : {"image_left", "depth_left", "flow", "seg_left", "dynamic_left"}) MakeDirs(d + sub);
    if (o.stereo) MakeDirs(d + "image_right");
    std::string poses_l, poses_r;
    for (int t = 0; t < N; ++t) {
      const SynthFrame f = scene.Render(t);
      WriteImage(d + Fmt("image_left/%06d_left.png", t), f.left);
      if (o.stereo) WriteImage(d + Fmt("image_right/%06d_right.png", t), f.right);
      WriteNpy(d + Fmt("depth_left/%06d_left_depth.npy", t), MakeNpy<float>({H, W}, f.depth.data.data()));
      WriteNpy(d + Fmt("seg_left/%06d_left_seg.npy", t), MakeNpy<uint8_t>({H, W}, f.instance.data.data()));
      WriteImage(d + Fmt("dynamic_left/%06d_left_dynamic.png", t), DynamicToVisible(f.dynamic_mask));
      if (!f.flow.empty())
        WriteNpy(d + Fmt2("flow/%06d_%06d_flow.npy", t, t + 1), MakeNpy<float>({H, W, 2}, f.flow.data.data()));
      poses_l += PoseLine(ToTartanAirPose(scene.CameraPose(t)));
      if (o.stereo) poses_r += PoseLine(ToTartanAirPose(scene.RightCameraPose(t)));
      if (w.progress) w.progress(t + 1, N);
    }
    WriteTextFile(d + "pose_left.txt", poses_l);
    if (o.stereo) WriteTextFile(d + "pose_right.txt", poses_r);
  } else {
    for (auto sub : {"rgbs", "depths", "masks", "flows", "dynamics"}) MakeDirs(d + sub);
    if (o.stereo) MakeDirs(d + "rgbs_right");
    const std::string ext = w.png_rgb ? "png" : "jpg";
    const int jpg = w.jpeg_quality;
    std::vector<float> Ks, Es;
    for (int t = 0; t < N; ++t) {
      const SynthFrame f = scene.Render(t);
      WriteImage(d + Fmt(("rgbs/rgb_%05d." + ext).c_str(), t), f.left, w.png_rgb ? 0 : jpg);
      if (o.stereo)
        WriteImage(d + Fmt(("rgbs_right/rgb_%05d." + ext).c_str(), t), f.right, w.png_rgb ? 0 : jpg);
      // depth png: uint16, metres = v / 65535 * 1000 (PointOdyssey's encoding).
      ImageU16 dep(W, H, 1);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const double v = std::round(double(f.depth.at(y, x)) / 1000.0 * 65535.0);
          dep.at(y, x) = uint16_t(std::min(65535.0, std::max(0.0, v)));
        }
      WritePng16File(d + Fmt("depths/depth_%05d.png", t), dep);
      WriteImage(d + Fmt("masks/mask_%05d.png", t), f.instance);
      WriteImage(d + Fmt("dynamics/dynamic_%05d.png", t), DynamicToVisible(f.dynamic_mask));
      if (!f.flow.empty()) WriteNpy(d + Fmt("flows/flow_%05d.npy", t), MakeNpy<float>({H, W, 2}, f.flow.data.data()));
      const auto K = scene.intrinsics();
      const float k9[9] = {float(K.fx), 0, float(K.cx), 0, float(K.fy), float(K.cy), 0, 0, 1};
      Ks.insert(Ks.end(), k9, k9 + 9);
      const Eigen::Matrix4d E = scene.CameraPose(t).matrix();
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) Es.push_back(float(E(r, c)));
      if (w.progress) w.progress(t + 1, N);
    }
    WriteNpz(d + "anno.npz", {{"intrinsics", MakeNpy<float>({N, 3, 3}, Ks.data())},
                              {"extrinsics", MakeNpy<float>({N, 4, 4}, Es.data())}});
  }
  WriteTextFile(d + "d3flow_synth.txt", Metadata(scene, w.layout));
}

}  // namespace data
}  // namespace d3flow
