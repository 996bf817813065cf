// Dataset readers, one file each under dataloader/readers/: TartanAir, PointOdyssey, TUM RGB-D, EuRoC MAV,
// KITTI odometry, Virtual KITTI 2 and plain image folders -> Sequence in our conventions (OpenCV camera axes,
// T_cw = world -> camera poses, RGB u8 frames, z-depth in metres). Layouts, conversions and calibration:
// docs/data.md (ours, TartanAir, PointOdyssey) and docs/datasets.md (the real datasets). Open-time checks (layout,
// calibration, timestamps, pose files) throw at once, naming the file and line; frames decode lazily and throw
// IoError naming the file (missing, undecodable, wrong dtype or size).
#pragma once

#include <array>
#include <string>
#include <vector>

#include "dataloader/sequence.h"

namespace d3flow {
namespace data {

// Every layout a reader knows.
enum class DatasetKind { kTartanAir, kPointOdyssey, kTum, kEuroc, kKitti, kVkitti2, kImageFolder };
// "tartanair" | "pointodyssey" | "tum" | "euroc" | "kitti" | "vkitti2" | "images" (InvalidArgument otherwise).
DatasetKind ParseDatasetKind(const std::string& s);
std::string DatasetKindName(DatasetKind k);

// ---- TartanAir, PointOdyssey, image folders (readers/tartanair.cc, pointodyssey.cc, image_folder.cc) ------------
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
  // A folder with one mask PNG per image (same stem; > 127 = moving object) -> the sequence's dynamic mask. Empty:
  // the DAVIS layout's Annotations/<res>/<video> beside JPEGImages/<res>/<video> when it has a mask for every image.
  std::string mask_dir;
};
Sequence ReadImageFolder(const std::string& dir, const std::string& name = "", const ImageFolderOptions& options = {});

// ---- the real datasets ------------------------------------------------------------------------------------------

// Pinhole camera with OpenCV's radial-tangential distortion (k1 k2 p1 p2 k3).
struct CameraCalibration {
  Intrinsics K;
  std::array<double, 5> dist{{0, 0, 0, 0, 0}};
  int width = 0, height = 0;
};

// ---- TUM RGB-D (readers/tum.cc) ---------------------------------------------------------------------------------
// Folder (e.g. rgbd_dataset_freiburg1_xyz): rgb.txt, depth.txt ("timestamp filename", '#' comments), rgb/*.png
// (640x480 RGB), depth/*.png (uint16, metres = v / 5000, 0 = missing), groundtruth.txt
// ("timestamp tx ty tz qx qy qz qw", camera optical frame in the mocap world: already OpenCV axes; T_cw = inverse).
// Frames: every rgb entry with a depth entry within max_dt (TUM's associate.py, 0.02 s); ground truth: the nearest
// groundtruth line within max_dt. Intrinsics of fr1/fr2/fr3 (TumCalibration) from the folder name
// ("freiburg1"/"fr1", ...) or TumOptions::camera.
struct TumOptions {
  int camera = 0;                // 1, 2, 3; 0 = from the folder name
  bool undistort = true;         // fr1/fr2: undistort rgb (bilinear) and depth (nearest) with K kept (as DROID does)
  bool use_depth = true;         // associate depth (frames need a depth entry) and expose load_depth
  double max_dt = 0.02;          // seconds, association tolerance
  bool trim_to_groundtruth = false;  // drop frames without ground truth (else gt_poses stays empty if any lacks it)
  bool override_intrinsics = false;  // use `intrinsics` (no distortion) instead of the fr1/2/3 calibration
  Intrinsics intrinsics;
  void Validate() const;
};
// fr1: 517.306408 516.469215 318.643040 255.313989, k 0.262383 -0.953104 -0.005358 0.002628 1.163314;
// fr2: 520.908620 521.007327 325.141442 249.701764, k 0.231222 -0.784899 -0.003257 -0.000105 0.917205;
// fr3: 535.4 539.2 320.1 247.6, no distortion (ORB-SLAM2's TUM1/2/3.yaml; 640x480). InvalidArgument for others.
CameraCalibration TumCalibration(int freiburg);
Sequence ReadTum(const std::string& dir, const std::string& name = "", const TumOptions& options = {});

// ---- EuRoC MAV (readers/euroc.cc) -------------------------------------------------------------------------------
// Folder holding mav0/ (or mav0 itself): cam{0,1}/data.csv ("#timestamp [ns],filename"), cam{0,1}/data/*.png
// (752x480 grey), cam{0,1}/sensor.yaml (T_BS row-major 4x4 sensor -> body, intrinsics [fu fv cu cv],
// radial-tangential distortion_coefficients [k1 k2 p1 p2], resolution), state_groundtruth_estimate0/data.csv
// ("timestamp, p_RS_R xyz, q_RS w x y z, ..." -- w first -- body in world). Frames are the cam0/cam1 pairs with
// equal timestamps, rectified with cv::stereoRectify (CALIB_ZERO_DISPARITY, alpha) + initUndistortRectifyMap
// (bilinear remap; without OpenCV: dataloader/rectify.h); intrinsics and baseline are the rectified ones.
// Ground-truth pose of the rectified left camera: T_cw = R_rect0 * (T_WB(t) * T_BS0)^-1, T_WB linearly
// interpolated (slerp) between the bracketing ground-truth samples, at most max_gap apart.
struct EurocOptions {
  bool rectify = true;     // false: raw distorted cam0/cam1 images, cam0 intrinsics, baseline from T_BS
  double alpha = 0;        // stereoRectify free scaling: 0 = only valid pixels, 1 = all source pixels
  double max_gap = 0.02;   // seconds between the ground-truth samples bracketing a frame
  bool trim_to_groundtruth = false;
  void Validate() const;
};
struct EurocCamera {
  CameraCalibration calib;
  std::array<double, 16> T_BS{};  // row-major, sensor -> body
};
// Parses an EuRoC sensor.yaml; InvalidArgument naming the file, line and field.
EurocCamera ReadEurocSensorYaml(const std::string& path);
Sequence ReadEuroc(const std::string& dir, const std::string& name = "", const EurocOptions& options = {});

// ---- KITTI odometry (readers/kitti.cc) --------------------------------------------------------------------------
// sequences/XX/: image_0/%06d.png (left grey), image_1/ (right grey), optional image_2/, image_3/ (colour),
// calib.txt ("P0: " .. "P3: " 12 numbers, 3x4 row-major rectified projections; "Tr:"), times.txt (s);
// poses: <root>/poses/XX.txt (N x 12, 3x4 row-major, cam0 in the world = cam0 of frame 0), looked up at
// dir/../../poses/<XX>.txt unless KittiOptions::poses_path is given. Intrinsics from P0 (P2 for colour),
// baseline = -P1[0,3] / P1[0,0] (colour: (P2[0,3] - P3[0,3]) / P2[0,0]); T_cw of camera c = [I | K^-1 P_c[:,3]] T_c0w.
struct KittiOptions {
  bool color = false;       // image_2/image_3 instead of image_0/image_1
  std::string poses_path;   // "" = dir/../../poses/<name of dir>.txt if it exists, else no ground truth
  void Validate() const;
};
Sequence ReadKitti(const std::string& dir, const std::string& name = "", const KittiOptions& options = {});

// ---- Virtual KITTI 2 (readers/vkitti2.cc) -----------------------------------------------------------------------
// SceneXX/<variation>/ (e.g. Scene01/clone): intrinsic.txt ("frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"),
// extrinsic.txt ("frame cameraID" + 16 numbers, row-major 4x4 world -> camera, OpenCV axes; cameras 0 and 1
// interleaved), frames/rgb/Camera_{0,1}/rgb_%05d.jpg, frames/depth/Camera_{0,1}/depth_%05d.png (uint16
// centimetres; 65535 = sky/far -> 0 = invalid). Baseline = x distance of camera 1 from camera 0 (0.532725 m in the
// dataset). Timestamps frame / 10 s.
struct Vkitti2Options {
  int camera = 0;  // left camera (0 or 1); the other is the right camera when it is to the right
  void Validate() const;
};
Sequence ReadVkitti2(const std::string& dir, const std::string& name = "", const Vkitti2Options& options = {});

// ---- dispatch and discovery (readers.cc) ------------------------------------------------------------------------

// The reader of `kind` with its default options.
Sequence ReadSequence(DatasetKind kind, const std::string& dir, const std::string& name = "");

// Sequence folders under `root` (root itself if it is one), sorted by name; names are the relative paths with
// '/' -> '_'. TartanAir: folders with image_left/; PointOdyssey: rgbs/; TUM: rgb.txt; EuRoC: mav0/cam0/data.csv
// (or cam0/data.csv); KITTI: calib.txt and image_0/ or image_2/; VKITTI2: intrinsic.txt and frames/;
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
