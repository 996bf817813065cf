// Stereo rectification without OpenCV (Eigen only), for builds without OpenCV (the GPU machine's): the same
// results as OpenCV 4's cv::stereoRectify (Bouguet, CALIB_ZERO_DISPARITY, alpha, new size = image size),
// cv::undistortPoints, cv::initUndistortRectifyMap (CV_32FC1) and cv::remap (INTER_LINEAR / INTER_NEAREST,
// BORDER_CONSTANT 0) for the pinhole + radial-tangential model (k1 k2 p1 p2 k3). The arithmetic follows OpenCV's
// (its 5-iteration undistortion, its float roundings, the 1/32-pixel fixed point of the 8-bit bilinear remap), so
// the two builds read EuRoC stereo alike; tests/dataloader/rectify_test.cc compares against OpenCV where present.
#pragma once

#include <Eigen/Core>

#include <array>
#include <vector>

#include "dataloader/image.h"
#include "dataloader/sequence.h"

namespace d3flow {
namespace data {

using RadTan = std::array<double, 5>;  // k1 k2 p1 p2 k3, OpenCV's order

// Normalised pinhole coordinates, undistorted -> distorted.
Eigen::Vector2d DistortRadTan(const RadTan& d, const Eigen::Vector2d& x);
// The inverse by OpenCV's fixed-point iteration x <- (x_d - tangential(x)) / radial(x), `iterations` times
// (cv::undistortPoints does 5; more converge to the exact inverse for moderate distortion).
Eigen::Vector2d UndistortRadTan(const RadTan& d, const Eigen::Vector2d& xd, int iterations = 5);

// Axis-angle vector <-> rotation matrix as cv::Rodrigues (the matrix is first made orthonormal, SVD).
Eigen::Vector3d RotationToRodrigues(const Eigen::Matrix3d& R);
Eigen::Matrix3d RodriguesToRotation(const Eigen::Vector3d& r);

struct StereoRectification {
  Eigen::Matrix3d R1, R2;            // rectified <- original camera, first and second
  Eigen::Matrix<double, 3, 4> P1, P2;  // rectified projections; P2(0,3) = fx * Tx (horizontal pair)
  Eigen::Matrix4d Q;                 // disparity-to-depth
};
// cv::stereoRectify(K1, D1, K2, D2, size, R, T, ..., CALIB_ZERO_DISPARITY, alpha, size). R, T: X2 = R X1 + T.
// alpha: -1 = OpenCV's default scaling, 0 = only valid pixels, 1 = every source pixel.
StereoRectification StereoRectify(const Intrinsics& K1, const RadTan& D1, const Intrinsics& K2, const RadTan& D2,
                                  int width, int height, const Eigen::Matrix3d& R, const Eigen::Vector3d& T,
                                  double alpha);

// Source pixel of each destination pixel (x, y row-major), as cv::initUndistortRectifyMap(K, D, R, P, size,
// CV_32FC1) gives map1, map2.
struct RemapTable {
  int width = 0, height = 0;
  std::vector<float> x, y;
};
RemapTable UndistortRectifyMap(const Intrinsics& K, const RadTan& D, const Eigen::Matrix3d& R,
                               const Eigen::Matrix3d& P, int width, int height);

// cv::remap(INTER_LINEAR, BORDER_CONSTANT 0) of an 8-bit image (any channel count): OpenCV's fixed point (source
// position rounded to 1/32 px, 15-bit weights).
ImageU8 RemapBilinear(const ImageU8& in, const RemapTable& m);
// cv::remap(INTER_NEAREST, BORDER_CONSTANT 0) of a one-channel float image (depth: no blending across edges).
ImageF32 RemapNearest(const ImageF32& in, const RemapTable& m);

}  // namespace data
}  // namespace d3flow
