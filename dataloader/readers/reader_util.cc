// Helpers shared by the dataset readers (reader_util.h).
#include "dataloader/readers/reader_util.h"

#ifdef D3FLOW_DATALOADER_HAS_OPENCV
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#endif

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "common/dir.h"
#include "common/error.h"
#include "dataloader/file_util.h"
#include "dataloader/npy.h"

namespace d3flow {
namespace data {
namespace reader_util {

namespace fs = std::filesystem;

std::string DefaultName(const std::string& dir) {
  std::string n = fs::path(dir).lexically_normal().filename().string();
  if (n.empty()) n = fs::path(dir).lexically_normal().parent_path().filename().string();
  return n.empty() ? "seq" : n;
}


std::string Normal(const std::string& dir) {
  std::string d = fs::path(dir).lexically_normal().string();
  while (d.size() > 1 && d.back() == '/') d.pop_back();
  return d;
}


std::string Where(const std::string& path, int line) { return path + ":" + std::to_string(line) + ": "; }

bool Blank(const std::string& l) {
  const size_t p = l.find_first_not_of(" \t\r");
  return p == std::string::npos || l[p] == '#';
}

std::vector<std::string> Split(const std::string& l, bool comma) {
  std::string s = l;
  if (comma) std::replace(s.begin(), s.end(), ',', ' ');
  std::istringstream in(s);
  std::vector<std::string> out;
  std::string t;
  while (in >> t) out.push_back(t);
  return out;
}

double ToDouble(const std::string& s, const std::string& where) {
  try {
    size_t k = 0;
    const double v = std::stod(s, &k);
    if (k != s.size()) throw std::invalid_argument(s);
    return v;
  } catch (const std::exception&) {
    throw InvalidArgument(where + "'" + s + "' is not a number");
  }
}


std::map<std::string, std::string> ReadKeyValues(const std::string& path) {
  std::map<std::string, std::string> kv;
  if (!IsFile(path)) return kv;
  for (const auto& l : ReadLines(path)) {
    auto e = l.find('=');
    if (e != std::string::npos) kv[l.substr(0, e)] = l.substr(e + 1);
  }
  return kv;
}

size_t CountFiles(const std::string& dir, const std::string& suffix) {
  size_t n = 0;
  for (const DirEntry& e : ListDir(dir)) {
    const std::string& f = e.name;
    if (f.size() >= suffix.size() && f.compare(f.size() - suffix.size(), suffix.size(), suffix) == 0) ++n;
  }
  return n;
}

std::vector<std::string> ListImages(const std::string& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (!e.is_regular_file()) continue;
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
    if (ext == ".jpg" || ext == ".jpeg" || ext == ".png") out.push_back(e.path().filename().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

ImageU8 DecodeRgb(const std::string& path, int want_w, int want_h) { return ReadRgbFile(path, want_w, want_h); }

DecodedImage DecodeRaw(const std::string& path, int want_w, int want_h) {
  return ReadImageFile(path, ImageRead::kUnchanged, want_w, want_h);
}

ImageU8 MaskFromPng(const std::string& path, int w, int h, bool dynamic_visible) {
  const DecodedImage m = DecodeRaw(path, w, h);
  ImageU8 out(w, h, 1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      int any = 0;  // the largest channel (a mask drawn in any colour), saturated to 8 bit
      for (int c = 0; c < m.channels; ++c) any = std::max(any, m.at(y, x, c));
      const uint8_t v = uint8_t(std::min(any, 255));
      out.at(y, x) = dynamic_visible ? (v >= 128 ? 0 : 1) : v;  // dynamic png: 255 = dynamic -> M_d = 0
    }
  return out;
}

// A float32 npy of shape (H, W) or (H, W, C).
ImageF32 NpyImage(const std::string& path, int w, int h, int c, bool allow_half) {
  const NpyArray a = ReadNpy(path);
  if (!(a.dtype == "<f4" || (allow_half && a.dtype == "<f2")))
    throw InvalidArgument(path + ": dtype " + a.dtype + ", expected <f4 (float32)");
  const bool ok = (c == 1 && a.shape.size() == 2 && a.shape[0] == h && a.shape[1] == w) ||
                  (a.shape.size() == 3 && a.shape[0] == h && a.shape[1] == w && a.shape[2] == c);
  if (!ok)
    throw InvalidArgument(path + ": shape " + a.ShapeString() + ", expected (" + std::to_string(h) + ", " +
                          std::to_string(w) + (c > 1 ? ", " + std::to_string(c) : "") + ")");
  ImageF32 out(w, h, c);
  out.data = a.ToFloat(path);
  return out;
}


// Any 8/16-bit grey or colour image -> RGB u8 (16-bit scaled down by 256, rounded, as cv::Mat::convertTo).
ImageU8 ToRgb(const DecodedImage& m, const std::string& path) {
  if (m.channels != 1 && m.channels != 3 && m.channels != 4)
    throw IoError(path, "unsupported channel count " + std::to_string(m.channels));
  ImageU8 out(m.width, m.height, 3);
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x)
      for (int c = 0; c < 3; ++c) {
        const int v = m.at(y, x, m.channels == 1 ? 0 : c);
        out.at(y, x, c) = m.bit_depth == 16 ? uint8_t(std::min(255L, std::lrint(v / 256.0))) : uint8_t(v);
      }
  return out;
}

DecodedImage Imread(const std::string& path, ImreadFlag flags, int want_w, int want_h) {
  return ReadImageFile(path, flags == kImreadColor ? ImageRead::kColor : ImageRead::kUnchanged, want_w, want_h);
}

// uint16 depth PNG -> metres (v * scale), `invalid` raw value -> 0.
ImageF32 DepthU16(const DecodedImage& m, const std::string& path, double scale, int invalid) {
  if (m.bit_depth != 16 || m.channels != 1) throw IoError(path, "depth must be a 1-channel uint16 PNG");
  ImageF32 out(m.width, m.height, 1);
  for (int y = 0; y < m.height; ++y)
    for (int x = 0; x < m.width; ++x) {
      const int v = m.at(y, x);
      out.at(y, x) = (v == 0 || v == invalid) ? 0.f : float(v * scale);
    }
  return out;
}


#ifdef D3FLOW_DATALOADER_HAS_OPENCV
cv::Mat ToCvK(const Intrinsics& K) {
  return (cv::Mat_<double>(3, 3) << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1);
}


ImageU8 RemapRgb(const ImageU8& in, const RemapMaps& m) {
  cv::Mat src(in.height, in.width, CV_8UC3, const_cast<uint8_t*>(in.data.data()));
  ImageU8 out(m.map1.cols, m.map1.rows, 3);
  cv::Mat dst(out.height, out.width, CV_8UC3, out.data.data());
  cv::remap(src, dst, m.map1, m.map2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  return out;
}

ImageF32 RemapDepthNearest(const ImageF32& in, const RemapMaps& m) {
  cv::Mat src(in.height, in.width, CV_32FC1, const_cast<float*>(in.data.data()));
  ImageF32 out(m.map1.cols, m.map1.rows, 1);
  cv::Mat dst(out.height, out.width, CV_32FC1, out.data.data());
  cv::remap(src, dst, m.map1, m.map2, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  return out;
}

// Undistortion maps (no rectification, new camera = K) as cv::initUndistortRectifyMap.
std::shared_ptr<RemapMaps> UndistortMaps(const Intrinsics& K, const std::array<double, 5>& dist, int W, int H) {
  auto maps = std::make_shared<RemapMaps>();
  cv::initUndistortRectifyMap(ToCvK(K), cv::Mat(1, 5, CV_64F, const_cast<double*>(dist.data())).clone(), cv::Mat(),
                              ToCvK(K), cv::Size(W, H), CV_32FC1, maps->map1, maps->map2);
  return maps;
}
#else
std::shared_ptr<RemapMaps> UndistortMaps(const Intrinsics& K, const std::array<double, 5>& d, int W, int H) {
  Eigen::Matrix3d Kc;
  Kc << K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1;
  return std::make_shared<RemapMaps>(UndistortRectifyMap(K, d, Eigen::Matrix3d::Identity(), Kc, W, H));
}
ImageU8 RemapRgb(const ImageU8& in, const RemapMaps& m) { return RemapBilinear(in, m); }
ImageF32 RemapDepthNearest(const ImageF32& in, const RemapMaps& m) { return RemapNearest(in, m); }
#endif

Eigen::Isometry3d FromRowMajor16(const std::array<double, 16>& a) {
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = a[size_t(r * 4 + c)];
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  // Re-orthonormalise (files carry ~1e-9 rounding).
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M.topLeftCorner<3, 3>(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  T.linear() = svd.matrixU() * svd.matrixV().transpose();
  T.translation() = M.topRightCorner<3, 1>();
  return T;
}

// Nearest index of `t` in sorted `ts` within max_dt, or -1.
int Nearest(const std::vector<double>& ts, double t, double max_dt) {
  if (ts.empty()) return -1;
  auto it = std::lower_bound(ts.begin(), ts.end(), t);
  int best = -1;
  double bd = max_dt;
  for (auto j : {it - ts.begin() - 1, it - ts.begin()})
    if (j >= 0 && j < long(ts.size()) && std::abs(ts[size_t(j)] - t) <= bd) {
      bd = std::abs(ts[size_t(j)] - t);
      best = int(j);
    }
  return best;
}

namespace {
Eigen::Isometry3d Interpolate(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b, double s) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(a.rotation()).slerp(s, Eigen::Quaterniond(b.rotation())).toRotationMatrix();
  T.translation() = (1 - s) * a.translation() + s * b.translation();
  return T;
}
}  // namespace

// Pose at t by interpolation between bracketing samples (at most max_gap apart, or within max_gap of one sample).
bool PoseAt(const std::vector<double>& ts, const std::vector<Eigen::Isometry3d>& T, double t, double max_gap,
            Eigen::Isometry3d* out) {
  if (ts.empty()) return false;
  auto it = std::lower_bound(ts.begin(), ts.end(), t);
  const long j = it - ts.begin();
  if (j < long(ts.size()) && std::abs(ts[size_t(j)] - t) < 1e-9) {
    *out = T[size_t(j)];
    return true;
  }
  if (j > 0 && j < long(ts.size()) && ts[size_t(j)] - ts[size_t(j - 1)] <= max_gap) {
    const double s = (t - ts[size_t(j - 1)]) / (ts[size_t(j)] - ts[size_t(j - 1)]);
    *out = Interpolate(T[size_t(j - 1)], T[size_t(j)], s);
    return true;
  }
  const int k = Nearest(ts, t, max_gap / 2);
  if (k < 0) return false;
  *out = T[size_t(k)];
  return true;
}


void TrimOrClear(Sequence& s, std::vector<bool>& has_gt, bool trim, std::vector<std::string>* a,
                 std::vector<std::string>* b, std::vector<std::string>* c) {
  const bool all = std::all_of(has_gt.begin(), has_gt.end(), [](bool x) { return x; });
  if (all) return;
  if (!trim) {
    s.gt_poses.clear();
    return;
  }
  Sequence t = s;
  t.intrinsics.clear();
  t.timestamps.clear();
  t.gt_poses.clear();
  std::vector<std::string> na, nb, nc;
  for (size_t i = 0; i < has_gt.size(); ++i) {
    if (!has_gt[i]) continue;
    t.intrinsics.push_back(s.intrinsics[i]);
    t.timestamps.push_back(s.timestamps[i]);
    t.gt_poses.push_back(s.gt_poses[i]);
    if (a) na.push_back((*a)[i]);
    if (b && !b->empty()) nb.push_back((*b)[i]);
    if (c && !c->empty()) nc.push_back((*c)[i]);
  }
  t.num_frames = int(t.timestamps.size());
  s = t;
  if (a) *a = na;
  if (b) *b = nb;
  if (c) *c = nc;
  has_gt.assign(size_t(s.num_frames), true);
}

}  // namespace reader_util
}  // namespace data
}  // namespace d3flow
