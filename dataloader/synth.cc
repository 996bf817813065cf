// Synthetic scene generator: scene layout from a seeded hash, ray casting against axis-aligned boxes in their
// own frames, multi-scale value-noise + tile textures (octaves fade out below the pixel footprint).
#include "dataloader/synth.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <thread>

#include "common/error.h"

namespace d3flow {
namespace data {

namespace {

constexpr double kPi = 3.14159265358979323846;

uint64_t Mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}
uint64_t Hash3(uint64_t a, uint64_t b, uint64_t c) { return Mix(Mix(Mix(a) ^ b) ^ c); }
double ToUnit(uint64_t h) { return double(h >> 11) * (1.0 / 9007199254740992.0); }

// Counter-based generator: the k-th draw is a pure function of (seed, stream, k).
class Rng {
 public:
  Rng(uint64_t seed, uint64_t stream) : seed_(Hash3(seed, stream, 0x5eed)) {}
  double Uniform(double lo, double hi) { return lo + (hi - lo) * ToUnit(Mix(seed_ + 0x632be59bd9b4e019ull * ++k_)); }
  Eigen::Vector3d UnitVector() {
    double z = Uniform(-1, 1), a = Uniform(0, 2 * kPi), r = std::sqrt(std::max(0.0, 1 - z * z));
    return {r * std::cos(a), r * std::sin(a), z};
  }

 private:
  uint64_t seed_;
  uint64_t k_ = 0;
};

double ValueNoise(uint64_t seed, double x, double y) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int64_t ix = int64_t(fx), iy = int64_t(fy);
  double tx = x - fx, ty = y - fy;
  tx = tx * tx * (3 - 2 * tx);
  ty = ty * ty * (3 - 2 * ty);
  auto h = [&](int64_t a, int64_t b) { return ToUnit(Hash3(seed, uint64_t(a), uint64_t(b))); };
  const double v00 = h(ix, iy), v10 = h(ix + 1, iy), v01 = h(ix, iy + 1), v11 = h(ix + 1, iy + 1);
  return (v00 * (1 - tx) + v10 * tx) * (1 - ty) + (v01 * (1 - tx) + v11 * tx) * ty;
}

Eigen::Vector3d HsvToRgb(double h, double s, double v) {
  h = (h - std::floor(h)) * 6;
  const int i = int(h) % 6;
  const double f = h - std::floor(h), p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  switch (i) {
    case 0: return {v, t, p};
    case 1: return {q, v, p};
    case 2: return {p, v, t};
    case 3: return {p, q, v};
    case 4: return {t, p, v};
    default: return {v, p, q};
  }
}

Eigen::Matrix3d AxisAngle(const Eigen::Vector3d& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
}

}  // namespace

void SynthOptions::Validate() const {
  const std::string o = "SynthOptions";
  D3FLOW_CHECK_OPTION(width >= 16 && width <= 8192, o, "width", std::to_string(width));
  D3FLOW_CHECK_OPTION(height >= 16 && height <= 8192, o, "height", std::to_string(height));
  D3FLOW_CHECK_OPTION(num_frames >= 2 && num_frames <= 100000, o, "num_frames", std::to_string(num_frames));
  D3FLOW_CHECK_OPTION(num_static_objects >= 0 && num_static_objects <= 64, o, "num_static_objects",
                      std::to_string(num_static_objects));
  D3FLOW_CHECK_OPTION(num_dynamic_objects >= 0 && num_dynamic_objects <= 64, o, "num_dynamic_objects",
                      std::to_string(num_dynamic_objects));
  D3FLOW_CHECK_OPTION(num_static_objects + num_dynamic_objects <= 250, o, "num_static_objects+num_dynamic_objects",
                      std::to_string(num_static_objects + num_dynamic_objects));
  D3FLOW_CHECK_OPTION(!stereo || baseline > 0, o, "baseline", std::to_string(baseline));
  D3FLOW_CHECK_OPTION(motion_scale > 0 && motion_scale <= 20, o, "motion_scale", std::to_string(motion_scale));
  D3FLOW_CHECK_OPTION(fps > 0, o, "fps", std::to_string(fps));
  D3FLOW_CHECK_OPTION(threads >= 1 && threads <= 256, o, "threads", std::to_string(threads));
  D3FLOW_CHECK_OPTION(focal_scale >= 0.2 && focal_scale <= 5, o, "focal_scale", std::to_string(focal_scale));
  D3FLOW_CHECK_OPTION(exposure_amp >= 0 && exposure_amp < 1, o, "exposure_amp", std::to_string(exposure_amp));
  D3FLOW_CHECK_OPTION(std::abs(exposure_drift) <= 4, o, "exposure_drift", std::to_string(exposure_drift));
  D3FLOW_CHECK_OPTION(blur_samples >= 1 && blur_samples <= 15 && blur_samples % 2 == 1, o, "blur_samples",
                      std::to_string(blur_samples));
  D3FLOW_CHECK_OPTION(shutter > 0 && shutter <= 1, o, "shutter", std::to_string(shutter));
  D3FLOW_CHECK_OPTION(mover_size_lo > 0 && mover_size_lo <= mover_size_hi && mover_size_hi <= 5, o,
                      "mover_size_lo/hi", std::to_string(mover_size_lo) + ".." + std::to_string(mover_size_hi));
  D3FLOW_CHECK_OPTION(mover_speed_lo > 0 && mover_speed_lo <= mover_speed_hi && mover_speed_hi <= 10, o,
                      "mover_speed_lo/hi", std::to_string(mover_speed_lo) + ".." + std::to_string(mover_speed_hi));
}

std::string SynthSceneName(SynthOptions::Scene s) {
  switch (s) {
    case SynthOptions::Scene::kRoom: return "room";
    case SynthOptions::Scene::kStreet: return "street";
    default: return "outdoor";
  }
}
std::string SynthMotionName(SynthOptions::Motion m) {
  switch (m) {
    case SynthOptions::Motion::kDefault: return "default";
    case SynthOptions::Motion::kForward: return "forward";
    case SynthOptions::Motion::kHandheld: return "handheld";
    default: return "rotation";
  }
}
SynthOptions::Scene ParseSynthScene(const std::string& s) {
  if (s == "room") return SynthOptions::Scene::kRoom;
  if (s == "street") return SynthOptions::Scene::kStreet;
  if (s == "outdoor") return SynthOptions::Scene::kOutdoor;
  throw InvalidArgument(OptionError("synth", "scene", s, "room | street | outdoor"));
}
SynthOptions::Motion ParseSynthMotion(const std::string& s) {
  if (s == "default") return SynthOptions::Motion::kDefault;
  if (s == "forward") return SynthOptions::Motion::kForward;
  if (s == "handheld") return SynthOptions::Motion::kHandheld;
  if (s == "rotation") return SynthOptions::Motion::kRotation;
  throw InvalidArgument(OptionError("synth", "motion", s, "default | forward | handheld | rotation"));
}

SynthOptions RandomizeSynthOptions(const SynthOptions& base, uint64_t seed) {
  SynthOptions o = base;
  o.seed = seed;
  Rng r(seed, 0xd17e);
  const double u = r.Uniform(0, 1);
  o.scene = u < 0.45 ? SynthOptions::Scene::kRoom : u < 0.8 ? SynthOptions::Scene::kStreet : SynthOptions::Scene::kOutdoor;
  const double m = r.Uniform(0, 1);
  o.motion = m < 0.25   ? SynthOptions::Motion::kDefault
             : m < 0.5  ? SynthOptions::Motion::kForward
             : m < 0.75 ? SynthOptions::Motion::kHandheld
                        : SynthOptions::Motion::kRotation;
  o.focal_scale = std::exp(r.Uniform(std::log(0.7), std::log(1.6)));
  o.motion_scale = r.Uniform(0.7, 1.5);
  o.exposure_amp = r.Uniform(0, 1) < 0.5 ? r.Uniform(0.05, 0.35) : 0.0;
  o.exposure_drift = r.Uniform(0, 1) < 0.5 ? r.Uniform(-1.0, 1.0) : 0.0;
  o.moving_light = r.Uniform(0, 1) < 0.3;
  if (r.Uniform(0, 1) < 0.3) {
    o.blur_samples = r.Uniform(0, 1) < 0.5 ? 3 : 5;
    o.shutter = r.Uniform(0.3, 0.9);
  }
  // Half the sequences static, the other half 1-6 movers.
  o.num_dynamic_objects = r.Uniform(0, 1) < 0.5 ? 0 : 1 + std::min(5, int(r.Uniform(0, 6)));
  o.num_static_objects = o.scene == SynthOptions::Scene::kOutdoor ? 6 + int(r.Uniform(0, 9)) : 2 + int(r.Uniform(0, 7));
  o.mover_size_lo = r.Uniform(0.5, 1.0);
  o.mover_size_hi = r.Uniform(1.2, 2.5);
  o.mover_speed_lo = r.Uniform(0.4, 1.0);
  o.mover_speed_hi = r.Uniform(1.2, 3.0);
  o.texture_variety = r.Uniform(0, 1) < 0.75;
  o.Validate();
  return o;
}

SynthOptions RandomizeDrivingOptions(const SynthOptions& base, uint64_t seed) {
  SynthOptions o = RandomizeSynthOptions(base, seed);
  Rng r(seed, 0xd21e);  // its own stream: the diverse draws above stay what they are for this seed
  o.scene = r.Uniform(0, 1) < 0.7 ? SynthOptions::Scene::kStreet : SynthOptions::Scene::kOutdoor;
  o.motion = SynthOptions::Motion::kForward;
  o.motion_scale = r.Uniform(1.0, 2.2);
  o.focal_scale = r.Uniform(0.9, 1.4);
  o.num_static_objects = o.scene == SynthOptions::Scene::kOutdoor ? 6 + int(r.Uniform(0, 9)) : 2 + int(r.Uniform(0, 7));
  o.Validate();
  return o;
}

SynthScene::SynthScene(const SynthOptions& options) : opt_(options) {
  opt_.Validate();
  K_.fx = 320.0 * opt_.width / 640.0 * opt_.focal_scale;
  K_.fy = 320.0 * opt_.height / 480.0 * opt_.focal_scale;
  K_.cx = opt_.width / 2.0;
  K_.cy = opt_.height / 2.0;
  Rng rng(opt_.seed, 1);
  const bool outdoor = opt_.scene == SynthOptions::Scene::kOutdoor;
  const bool street = opt_.scene == SynthOptions::Scene::kStreet || outdoor;
  const double ms = opt_.motion_scale;
  const int N = opt_.num_frames;
  auto period = [&](double lo, double hi) { return 2 * kPi / rng.Uniform(lo, hi) * ms; };
  if (!street) {
    const double hx = rng.Uniform(3.5, 5), hz = rng.Uniform(3.5, 5), hy = rng.Uniform(1.4, 1.8);
    env_lo_ = {-hx, -hy, -hz};
    env_hi_ = {hx, hy, hz};
    c0_ = {rng.Uniform(-0.3, 0.3), rng.Uniform(-0.2, 0.2), rng.Uniform(-0.3, 0.3)};
    c_amp_ = {rng.Uniform(1.2, 1.8), rng.Uniform(0.15, 0.3), rng.Uniform(1.2, 1.8)};
    c_freq_ = {period(90, 140), period(60, 100), period(90, 140)};
    c_vel_ = Eigen::Vector3d::Zero();
    r_amp_ = {rng.Uniform(0.08, 0.15), rng.Uniform(0.4, 0.7), rng.Uniform(0.05, 0.1)};  // pitch, yaw, roll
    r_freq_ = {period(50, 90), period(110, 170), period(40, 80)};
    yaw0_ = rng.Uniform(-kPi, kPi);
  } else {
    const double speed = 0.15 * ms;
    const double len = speed * N + 60;
    env_lo_ = {-rng.Uniform(5, 7), -12, -10};
    env_hi_ = {rng.Uniform(5, 7), 1.6, len};
    c0_ = {0, 0, 0};
    c_amp_ = {rng.Uniform(0.6, 1.2), rng.Uniform(0.05, 0.12), 0};
    c_freq_ = {period(60, 100), period(20, 40), period(60, 100)};
    c_vel_ = {0, 0, speed};
    r_amp_ = {rng.Uniform(0.03, 0.06), rng.Uniform(0.15, 0.3), rng.Uniform(0.02, 0.05)};
    r_freq_ = {period(40, 70), period(60, 120), period(30, 60)};
    yaw0_ = 0;
  }
  c_phase_ = {rng.Uniform(0, 2 * kPi), rng.Uniform(0, 2 * kPi), rng.Uniform(0, 2 * kPi)};
  r_phase_ = {rng.Uniform(0, 2 * kPi), rng.Uniform(0, 2 * kPi), rng.Uniform(0, 2 * kPi)};
  env_seed_ = Hash3(opt_.seed, 2, 0);
  // Diversity: drawn from their own streams, so the default options keep every draw above (and their bytes).
  if (outdoor) {  // open ground with far sky: a much wider, taller box
    Rng ro(opt_.seed, 7);
    env_lo_ = {-ro.Uniform(30, 45), -ro.Uniform(18, 30), -20};
    env_hi_.x() = ro.Uniform(30, 45);
    c_amp_.x() = ro.Uniform(0.5, 2.0);
    // Driving speed (the street's 0.15 m/frame gives ~2 px of flow against 10-30 m far scenery).
    c_vel_.z() = ro.Uniform(0.3, 0.5) * ms;
    env_hi_.z() = c_vel_.z() * N + 100;
  }
  if (opt_.motion != SynthOptions::Motion::kDefault) {
    Rng rm(opt_.seed, 5);
    auto per = [&](double lo, double hi) { return 2 * kPi / rm.Uniform(lo, hi) * ms; };
    j_amp_ = jr_amp_ = Eigen::Vector3d::Zero();
    j_freq_ = jr_freq_ = j_phase_ = jr_phase_ = Eigen::Vector3d::Zero();
    switch (opt_.motion) {
      case SynthOptions::Motion::kForward: {
        if (!street) {
          // Walk forward around the room on a circle of radius r (a straight walk across a 7-10 m room at a
          // speed that gives usable flow would hit the wall within 100 frames): position on the circle, the view
          // along its tangent, i.e. forward motion plus a steady turn of speed / r per frame.
          const double r = std::max(1.5, std::min(env_hi_.x(), env_hi_.z()) - rm.Uniform(0.8, 1.4));
          const double speed = rm.Uniform(0.07, 0.11) * ms;
          const double w = (rm.Uniform(0, 1) < 0.5 ? -1 : 1) * speed / r;
          c0_ = {rm.Uniform(-0.2, 0.2), rm.Uniform(-0.2, 0.2), rm.Uniform(-0.2, 0.2)};
          c_vel_ = Eigen::Vector3d::Zero();
          // x = -r cos(w t + yaw0), z = r sin(w t + yaw0): velocity r w (sin, 0, cos)(yaw) = forward for w > 0
          // (for w < 0 the circle is walked the other way round, still forward).
          const double sgn = w > 0 ? 1 : -1;
          c_amp_ = {sgn * r, rm.Uniform(0.02, 0.06), sgn * r};
          c_freq_ = {w, c_freq_.y(), w};
          c_phase_ = {yaw0_ - kPi / 2, c_phase_.y(), yaw0_};
          yaw_rate_ = w;
          r_amp_ = {rm.Uniform(0.01, 0.04), rm.Uniform(0.02, 0.06), rm.Uniform(0.005, 0.03)};
        } else {
          c_vel_ = {0, 0, rm.Uniform(0.35, 0.7) * ms};
          env_hi_.z() = std::max(env_hi_.z(), c_vel_.z() * N + 60);
          c_amp_ = {rm.Uniform(0.05, 0.3), rm.Uniform(0.02, 0.06), 0.0};
          r_amp_ = {rm.Uniform(0.01, 0.04), rm.Uniform(0.03, 0.12), rm.Uniform(0.005, 0.03)};
        }
        break;
      }
      case SynthOptions::Motion::kHandheld: {
        c_amp_ *= rm.Uniform(0.35, 0.6);
        r_amp_ *= rm.Uniform(0.3, 0.6);
        c_vel_ *= 0.8;
        shake_ = true;
        for (int i = 0; i < 3; ++i) {
          j_amp_[i] = rm.Uniform(0.004, 0.015);
          j_freq_[i] = per(3, 7);
          j_phase_[i] = rm.Uniform(0, 2 * kPi);
          jr_amp_[i] = rm.Uniform(0.3, 1.2) * kPi / 180;
          jr_freq_[i] = per(3, 8);
          jr_phase_[i] = rm.Uniform(0, 2 * kPi);
        }
        break;
      }
      default: {  // rotation-heavy
        // A little translation (1-3 cm/frame in rooms) keeps the epipolar pair test (parallax >= 0.5 deg) passable.
        c_amp_ *= rm.Uniform(0.15, 0.3);
        c_vel_ *= 0.2;
        r_amp_ = {rm.Uniform(0.15, 0.4), rm.Uniform(0.6, 1.3), rm.Uniform(0.05, 0.15)};
        r_freq_ = {per(50, 90), per(60, 120), per(40, 80)};
        yaw_rate_ = (rm.Uniform(0, 1) < 0.5 ? -1 : 1) * rm.Uniform(0.0, 1.2) * kPi / 180 * ms;
        break;
      }
    }
  }
  if (opt_.exposure_amp > 0 || opt_.exposure_drift != 0 || opt_.moving_light) {
    lighting_ = true;
    Rng rl(opt_.seed, 8);
    exp_period_ = rl.Uniform(20, 60);
    exp_phase_ = rl.Uniform(0, 2 * kPi);
    const Eigen::Vector3d span = env_hi_ - env_lo_;
    Eigen::Vector3d a, b;
    for (int i = 0; i < 3; ++i) {
      const double lo = i == 2 && street ? 0.0 : env_lo_[i] + 0.2 * span[i];
      const double hi = i == 2 && street ? std::min(env_hi_[i], 0.3 * N + 10) : env_hi_[i] - 0.2 * span[i];
      a[i] = rl.Uniform(lo, hi);
      b[i] = rl.Uniform(lo, hi);
    }
    if (!street) a.y() = b.y() = env_lo_.y() + 0.4;  // under the ceiling
    light_p0_ = a;
    light_v_ = (b - a) / std::max(1, N - 1);
    light_r_ = street ? rl.Uniform(4, 8) : rl.Uniform(2, 4);
  }

  // Minimum distance from a point to the camera centres along the trajectory.
  std::vector<Eigen::Vector3d> centres;
  for (int t = 0; t < N; ++t) centres.push_back(CameraPose(t).inverse().translation());
  auto clearance = [&](const Eigen::Vector3d& p) {
    double d = std::numeric_limits<double>::max();
    for (const auto& c : centres) d = std::min(d, (c - p).norm());
    return d;
  };
  for (int k = 0; k < opt_.num_static_objects; ++k) {
    Box b;
    for (int tries = 0; tries < 60; ++tries) {
      b.half = {rng.Uniform(0.25, 0.7), rng.Uniform(0.25, 0.7), rng.Uniform(0.25, 0.7)};
      if (!street) {
        b.p0 = {rng.Uniform(env_lo_.x() + 0.8, env_hi_.x() - 0.8), env_hi_.y() - b.half.y(),
                rng.Uniform(env_lo_.z() + 0.8, env_hi_.z() - 0.8)};
      } else {
        const double side = rng.Uniform(0, 1) < 0.5 ? -1 : 1;
        b.p0 = {side * rng.Uniform(2.5, 4.5), env_hi_.y() - b.half.y(), rng.Uniform(0, env_hi_.z() - 40)};
        if (outdoor) {  // buildings / trees scattered over the open ground
          b.half *= 1.0 + 3.0 * ToUnit(Hash3(opt_.seed, 9, uint64_t(k * 64 + tries)));
          b.p0.x() = side * (3.0 + 17.0 * ToUnit(Hash3(opt_.seed, 10, uint64_t(k * 64 + tries))));
          b.p0.y() = env_hi_.y() - b.half.y();
        }
      }
      if (clearance(b.p0) > b.half.norm() + 0.8) break;
    }
    b.R0 = AxisAngle({0, 1, 0}, rng.Uniform(-kPi, kPi));
    b.v = b.a = Eigen::Vector3d::Zero();
    b.axis = {0, 1, 0};
    b.tex_seed = Hash3(opt_.seed, 3, uint64_t(k));
    objects_.push_back(b);
  }
  Rng rv(opt_.seed, 6);
  for (int k = 0; k < opt_.num_dynamic_objects; ++k) {
    Box b;
    b.dynamic = true;
    const double size_f = opt_.mover_size_lo == opt_.mover_size_hi ? opt_.mover_size_lo
                                                                   : rv.Uniform(opt_.mover_size_lo, opt_.mover_size_hi);
    const double speed_f = opt_.mover_speed_lo == opt_.mover_speed_hi
                               ? opt_.mover_speed_lo
                               : rv.Uniform(opt_.mover_speed_lo, opt_.mover_speed_hi);
    const int tm = N / 2;
    const Eigen::Isometry3d T_wc = CameraPose(tm).inverse();
    for (int tries = 0; tries < 60; ++tries) {
      b.half = {rng.Uniform(0.2, 0.45), rng.Uniform(0.2, 0.45), rng.Uniform(0.2, 0.45)};
      if (size_f != 1.0) b.half *= size_f;  // (Eigen folds chained scalar products: keep the original expression)
      const Eigen::Vector3d p_c(rng.Uniform(-1.0, 1.0), rng.Uniform(-0.4, 0.4), rng.Uniform(2.0, 3.5));
      const Eigen::Vector3d p = T_wc * p_c;
      b.v = rng.UnitVector() * rng.Uniform(0.02, 0.05) * ms;
      if (speed_f != 1.0) b.v *= speed_f;
      b.v.y() *= 0.3;
      b.a = Eigen::Vector3d(rng.Uniform(-0.2, 0.2), rng.Uniform(-0.1, 0.1), rng.Uniform(-0.2, 0.2));
      b.f = 2 * kPi / rng.Uniform(40, 80) * ms * speed_f;
      b.p0 = p - b.v * tm - b.a * std::sin(b.f * tm);
      double worst = std::numeric_limits<double>::max();
      for (int t = 0; t < N; ++t) {
        const Eigen::Vector3d pt = b.p0 + b.v * t + b.a * std::sin(b.f * t);
        worst = std::min(worst, (centres[size_t(t)] - pt).norm());
      }
      if (worst > b.half.norm() + 0.5) break;
    }
    b.R0 = AxisAngle(rng.UnitVector(), rng.Uniform(-kPi, kPi));
    b.axis = rng.UnitVector();
    b.w = rng.Uniform(1.0, 3.0) * kPi / 180 * ms * speed_f;
    b.tex_seed = Hash3(opt_.seed, 4, uint64_t(k));
    objects_.push_back(b);
  }
}

Eigen::Isometry3d SynthScene::CameraPose(int t) const { return CameraPoseAt(double(t)); }

Eigen::Isometry3d SynthScene::CameraPoseAt(double tt) const {
  Eigen::Vector3d c;
  for (int i = 0; i < 3; ++i) c[i] = c0_[i] + c_amp_[i] * std::sin(c_freq_[i] * tt + c_phase_[i]) + c_vel_[i] * tt;
  double pitch = r_amp_.x() * std::sin(r_freq_.x() * tt + r_phase_.x());
  double yaw = yaw0_ + r_amp_.y() * std::sin(r_freq_.y() * tt + r_phase_.y());
  double roll = r_amp_.z() * std::sin(r_freq_.z() * tt + r_phase_.z());
  if (yaw_rate_ != 0) yaw += yaw_rate_ * tt;
  if (shake_) {
    for (int i = 0; i < 3; ++i) c[i] += j_amp_[i] * std::sin(j_freq_[i] * tt + j_phase_[i]);
    pitch += jr_amp_.x() * std::sin(jr_freq_.x() * tt + jr_phase_.x());
    yaw += jr_amp_.y() * std::sin(jr_freq_.y() * tt + jr_phase_.y());
    roll += jr_amp_.z() * std::sin(jr_freq_.z() * tt + jr_phase_.z());
  }
  const Eigen::Matrix3d R_wc =
      AxisAngle({0, 1, 0}, yaw) * AxisAngle({1, 0, 0}, pitch) * AxisAngle({0, 0, 1}, roll);
  Eigen::Isometry3d T_wc = Eigen::Isometry3d::Identity();
  T_wc.linear() = R_wc;
  T_wc.translation() = c;
  return T_wc.inverse();
}

Eigen::Isometry3d SynthScene::RightCameraPose(int t) const {
  Eigen::Isometry3d T_rl = Eigen::Isometry3d::Identity();
  T_rl.translation() = Eigen::Vector3d(-opt_.baseline, 0, 0);
  return T_rl * CameraPose(t);
}

Eigen::Isometry3d SynthScene::ObjectPose(int k, int t) const { return ObjectPoseAt(k, double(t)); }

double SynthScene::LightGain(double t, const Eigen::Vector3d& X) const {
  if (!lighting_) return 1.0;
  const int N = opt_.num_frames;
  double g = std::exp(opt_.exposure_drift * (t / std::max(1, N - 1) - 0.5)) *
             (1 + opt_.exposure_amp * std::sin(2 * kPi * t / exp_period_ + exp_phase_));
  if (opt_.moving_light) {
    const Eigen::Vector3d L = light_p0_ + light_v_ * t;
    g *= 0.45 + 1.1 / (1 + (X - L).squaredNorm() / (light_r_ * light_r_));
  }
  return g;
}

Eigen::Isometry3d SynthScene::ObjectPoseAt(int k, double t) const {
  const Box& b = objects_[size_t(k)];
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (!b.dynamic) {
    T.linear() = b.R0;
    T.translation() = b.p0;
    return T;
  }
  T.linear() = AxisAngle(b.axis, b.w * t) * b.R0;
  T.translation() = b.p0 + b.v * t + b.a * std::sin(b.f * t);
  return T;
}

SynthScene::Hit SynthScene::Cast(const Eigen::Vector3d& o, const Eigen::Vector3d& d,
                                 const std::vector<Eigen::Isometry3d>& T_ow, const Eigen::Vector3d*) const {
  Hit best{std::numeric_limits<double>::max(), -1, 0, Eigen::Vector3d::Zero()};
  // Environment: the camera is inside; the exit face is the visible one.
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-15) continue;
    const double s = ((d[a] > 0 ? env_hi_[a] : env_lo_[a]) - o[a]) / d[a];
    if (s > 0 && s < best.s) best = {s, -1, a * 2 + (d[a] > 0 ? 1 : 0), Eigen::Vector3d::Zero()};
  }
  best.p_local = o + best.s * d;
  constexpr double kNear = 0.05;
  for (size_t k = 0; k < objects_.size(); ++k) {
    const Eigen::Vector3d ol = T_ow[k] * o, dl = T_ow[k].linear() * d;
    const Eigen::Vector3d& h = objects_[k].half;
    double tn = -std::numeric_limits<double>::max(), tf = std::numeric_limits<double>::max();
    int axis = -1;
    bool miss = false;
    for (int a = 0; a < 3 && !miss; ++a) {
      if (std::abs(dl[a]) < 1e-15) {
        if (std::abs(ol[a]) > h[a]) miss = true;
        continue;
      }
      double t1 = (-h[a] - ol[a]) / dl[a], t2 = (h[a] - ol[a]) / dl[a];
      if (t1 > t2) std::swap(t1, t2);
      if (t1 > tn) {
        tn = t1;
        axis = a;
      }
      tf = std::min(tf, t2);
    }
    if (miss || axis < 0 || tn > tf || tn < kNear || tn >= best.s) continue;
    const Eigen::Vector3d pl = ol + tn * dl;
    best = {tn, int(k), axis * 2 + (pl[axis] > 0 ? 1 : 0), pl};
  }
  return best;
}

void SynthScene::Shade(const Hit& h, double footprint, uint8_t* rgb, double gain) const {
  const Eigen::Vector3d col = ShadeColor(h, footprint);
  for (int i = 0; i < 3; ++i) rgb[i] = uint8_t(std::clamp(std::lround(col[i] * gain * 255.0), 0l, 255l));
}

Eigen::Vector3d SynthScene::ShadeColor(const Hit& h, double footprint) const {
  const uint64_t obj_seed = h.object < 0 ? env_seed_ : objects_[size_t(h.object)].tex_seed;
  const uint64_t seed = Hash3(obj_seed, uint64_t(h.face), 7);
  const int a = h.face / 2, b = (a + 1) % 3, c = (a + 2) % 3;
  double u = h.p_local[b], v = h.p_local[c];
  // Texture styles (texture_variety): 0 = noise + tiles (the original), 1 = stripes, 2 = checker, 3 = weak
  // texture (low contrast, no joints), 4 = fine grain (small tiles, strong noise).
  const int style = opt_.texture_variety ? int(Mix(seed + 5) % 5) : 0;
  double noise_gain = 1.0, tile_scale = 1.0;
  if (style == 3) noise_gain = 0.3, tile_scale = 0;
  if (style == 4) noise_gain = 1.5, tile_scale = 0.35;
  const double hue = ToUnit(Mix(seed)), sat = 0.25 + 0.5 * ToUnit(Mix(seed + 1)), val = 0.45 + 0.4 * ToUnit(Mix(seed + 2));
  const Eigen::Vector3d base = HsvToRgb(hue, sat, val), alt = HsvToRgb(hue + 0.45, sat, val);
  // Multi-scale value noise: periods 1.6 m .. 5 cm; an octave fades out when it gets below ~3 pixels.
  double n = 0;
  double period = 1.6, amp = 1.0;
  for (int o = 0; o < 6; ++o, period *= 0.5, amp *= 0.75) {
    const double att = std::clamp(period / (footprint * 3.0) - 1.0, 0.0, 1.0);
    if (att <= 0) break;
    n += amp * att * (ValueNoise(seed + 11 + uint64_t(o), u / period, v / period) - 0.5);
  }
  double mixc = 0.5 * ValueNoise(seed + 97, u / 0.9, v / 0.9);
  if (style == 1 || style == 2) {
    // Stripes / checker between the two colours, anti-aliased by the footprint.
    const double per = 0.15 + 0.5 * ToUnit(Mix(seed + 6));
    const double att = std::clamp(per / (footprint * 4.0) - 0.5, 0.0, 1.0);
    const double su = std::sin(2 * kPi * u / per);
    const double sq = style == 1 ? su : su * std::sin(2 * kPi * v / per);
    mixc = 0.5 + att * 0.5 * std::clamp(3.0 * sq, -1.0, 1.0) * 0.9 + (1 - att) * (mixc - 0.5) * 0.2;
  }
  if (noise_gain != 1.0) n *= noise_gain;
  // Tiles with dark joints: corners for the feature detectors.
  double tile = 0.3 + 0.6 * ToUnit(Mix(seed + 3));
  if (tile_scale != 1.0 && tile_scale > 0) tile *= tile_scale;
  const double fu = u / tile - std::floor(u / tile), fv = v / tile - std::floor(v / tile);
  const double joint = 0.07;
  const double line_att = std::clamp(tile * joint / footprint - 0.5, 0.0, 1.0);
  const double line = tile_scale > 0 && (fu < joint || fv < joint) ? 1.0 - 0.5 * line_att : 1.0;
  const double face_light = 0.8 + 0.05 * double((h.face * 37) % 5);
  const double g = std::clamp(0.8 + 1.0 * n, 0.1, 1.8) * line * face_light;
  Eigen::Vector3d col;
  for (int i = 0; i < 3; ++i) col[i] = ((1 - mixc) * base[i] + mixc * alt[i]) * g;
  return col;
}

void SynthScene::RenderRgb(const Eigen::Isometry3d& T_cw, const std::vector<Eigen::Isometry3d>& T_ow, ImageU8* out,
                           SynthFrame* full, int t, double time, std::vector<double>* accum) const {
  const int W = opt_.width, H = opt_.height;
  const Eigen::Isometry3d T_wc = T_cw.inverse();
  const Eigen::Vector3d o = T_wc.translation();
  const Eigen::Matrix3d R_wc = T_wc.linear();
  const bool want_flow = full && t + 1 < opt_.num_frames;
  Eigen::Isometry3d T_cw1 = Eigen::Isometry3d::Identity();
  std::vector<Eigen::Isometry3d> motion(objects_.size(), Eigen::Isometry3d::Identity());  // X(t) -> X(t+1), world
  if (want_flow) {
    T_cw1 = CameraPose(t + 1);
    for (size_t k = 0; k < objects_.size(); ++k)
      if (objects_[k].dynamic) motion[k] = ObjectPose(int(k), t + 1) * T_ow[k];
  }
  auto rows = [&](int y0, int y1) {
    for (int y = y0; y < y1; ++y) {
      for (int x = 0; x < W; ++x) {
        const Eigen::Vector3d dc((x - K_.cx) / K_.fx, (y - K_.cy) / K_.fy, 1.0);
        const Eigen::Vector3d dw = R_wc * dc;
        const Hit h = Cast(o, dw, T_ow);
        if (accum) {
          const Eigen::Vector3d col = ShadeColor(h, h.s / K_.fx) * (LightGain(time, o + h.s * dw) * 255.0);
          double* a = &(*accum)[(size_t(y) * W + x) * 3];
          for (int i = 0; i < 3; ++i) a[i] += col[i];
        } else if (lighting_) {
          Shade(h, h.s / K_.fx, &out->at(y, x, 0), LightGain(time, o + h.s * dw));
        } else {
          Shade(h, h.s / K_.fx, &out->at(y, x, 0));
        }
        if (!full) continue;
        full->depth.at(y, x) = float(h.s);
        full->instance.at(y, x) = uint8_t(h.object + 1);
        const bool dyn = h.object >= 0 && objects_[size_t(h.object)].dynamic;
        full->dynamic_mask.at(y, x) = dyn ? 0 : 1;
        if (want_flow) {
          Eigen::Vector3d X = o + h.s * dw;
          if (dyn) X = motion[size_t(h.object)] * X;
          const Eigen::Vector3d xc = T_cw1 * X;
          float fu = std::numeric_limits<float>::quiet_NaN(), fv = fu;
          if (xc.z() > 1e-6) {
            fu = float(K_.fx * xc.x() / xc.z() + K_.cx - x);
            fv = float(K_.fy * xc.y() / xc.z() + K_.cy - y);
          }
          full->flow.at(y, x, 0) = fu;
          full->flow.at(y, x, 1) = fv;
        }
      }
    }
  };
  const int nt = std::min(opt_.threads, H);
  if (nt <= 1) {
    rows(0, H);
    return;
  }
  std::vector<std::thread> pool;
  for (int i = 0; i < nt; ++i) pool.emplace_back(rows, H * i / nt, H * (i + 1) / nt);
  for (auto& th : pool) th.join();
}

SynthFrame SynthScene::Render(int t) const {
  if (t < 0 || t >= opt_.num_frames)
    throw InvalidArgument("SynthScene::Render: frame " + std::to_string(t) + " out of range [0, " +
                          std::to_string(opt_.num_frames) + ")");
  const int W = opt_.width, H = opt_.height;
  SynthFrame f;
  f.left = ImageU8(W, H, 3);
  f.depth = ImageF32(W, H, 1);
  f.instance = ImageU8(W, H, 1);
  f.dynamic_mask = ImageU8(W, H, 1);
  if (t + 1 < opt_.num_frames) f.flow = ImageF32(W, H, 2);
  std::vector<Eigen::Isometry3d> T_ow;
  for (int k = 0; k < num_objects(); ++k) T_ow.push_back(ObjectPose(k, t).inverse());
  if (opt_.stereo) f.right = ImageU8(W, H, 3);
  const int S = opt_.blur_samples;
  if (S <= 1) {
    RenderRgb(CameraPose(t), T_ow, &f.left, &f, t, double(t), nullptr);
    if (opt_.stereo) RenderRgb(RightCameraPose(t), T_ow, &f.right, nullptr, t, double(t), nullptr);
    return f;
  }
  // Motion blur: mean of S sub-frame renders over the shutter; the centre one (k = S/2, time t) also writes the
  // ground truth, so depth / flow / masks are those of time t exactly.
  Eigen::Isometry3d T_rl = Eigen::Isometry3d::Identity();
  T_rl.translation() = Eigen::Vector3d(-opt_.baseline, 0, 0);
  std::vector<double> acc_l(size_t(W) * H * 3, 0.0), acc_r(opt_.stereo ? acc_l.size() : 0, 0.0);
  for (int k = 0; k < S; ++k) {
    const bool centre = k == S / 2;
    const double tk = centre ? double(t) : t + (double(k) / (S - 1) - 0.5) * opt_.shutter;
    std::vector<Eigen::Isometry3d> T_owk;
    for (int j = 0; j < num_objects(); ++j) T_owk.push_back(ObjectPoseAt(j, tk).inverse());
    const Eigen::Isometry3d T_cw = CameraPoseAt(tk);
    RenderRgb(T_cw, T_owk, &f.left, centre ? &f : nullptr, t, tk, &acc_l);
    if (opt_.stereo) RenderRgb(T_rl * T_cw, T_owk, &f.right, nullptr, t, tk, &acc_r);
  }
  auto finish = [S](const std::vector<double>& acc, ImageU8* im) {
    for (size_t i = 0; i < acc.size(); ++i)
      im->data[i] = uint8_t(std::clamp(std::lround(acc[i] / S), 0l, 255l));
  };
  finish(acc_l, &f.left);
  if (opt_.stereo) finish(acc_r, &f.right);
  return f;
}

Sequence SynthScene::AsSequence(const std::string& name) const {
  auto scene = std::make_shared<SynthScene>(*this);
  Sequence s;
  s.name = name;
  s.source_path = "synth:seed=" + std::to_string(opt_.seed);
  s.num_frames = opt_.num_frames;
  s.width = opt_.width;
  s.height = opt_.height;
  s.intrinsics.assign(size_t(s.num_frames), K_);
  for (int t = 0; t < s.num_frames; ++t) {
    s.timestamps.push_back(t / opt_.fps);
    s.gt_poses.push_back(geo::PoseToVec7(CameraPose(t)));
  }
  s.load_left = [scene](int i) { return scene->Render(i).left; };
  if (opt_.stereo) {
    s.baseline = opt_.baseline;
    s.load_right = [scene](int i) { return scene->Render(i).right; };
  }
  s.load_depth = [scene](int i) { return scene->Render(i).depth; };
  s.load_flow = [scene](int i) { return scene->Render(i).flow; };
  s.load_dynamic_mask = [scene](int i) { return scene->Render(i).dynamic_mask; };
  s.load_object_mask = [scene](int i) { return scene->Render(i).instance; };
  return s;
}

}  // namespace data
}  // namespace d3flow
