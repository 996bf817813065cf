// d3flow.v1 <-> server types.
#include "server/convert.h"

#include <cmath>

#include <Eigen/Geometry>

#include "common/error.h"

namespace d3flow {
namespace server {

v1::JobState ToProto(JobState s) {
  switch (s) {
    case JobState::kQueued: return v1::JOB_STATE_QUEUED;
    case JobState::kRunning: return v1::JOB_STATE_RUNNING;
    case JobState::kSucceeded: return v1::JOB_STATE_SUCCEEDED;
    case JobState::kFailed: return v1::JOB_STATE_FAILED;
    case JobState::kCancelled: return v1::JOB_STATE_CANCELLED;
  }
  return v1::JOB_STATE_UNSPECIFIED;
}

JobState FromProto(v1::JobState s) {
  switch (s) {
    case v1::JOB_STATE_RUNNING: return JobState::kRunning;
    case v1::JOB_STATE_SUCCEEDED: return JobState::kSucceeded;
    case v1::JOB_STATE_FAILED: return JobState::kFailed;
    case v1::JOB_STATE_CANCELLED: return JobState::kCancelled;
    default: return JobState::kQueued;
  }
}

v1::Mode ToProto(slam::Mode m) {
  switch (m) {
    case slam::Mode::kMono: return v1::MODE_MONO;
    case slam::Mode::kStereo: return v1::MODE_STEREO;
    case slam::Mode::kRgbd: return v1::MODE_RGBD;
  }
  return v1::MODE_UNSPECIFIED;
}

void ToProto(const JobSnapshot& s, v1::Job* out) {
  out->set_id(s.id);
  out->set_name(s.name);
  out->set_state(ToProto(s.state));
  auto* p = out->mutable_progress();
  p->set_frames_total(s.frames_total);
  p->set_frames_processed(s.frames_processed);
  p->set_keyframes(s.keyframes);
  p->set_fps(s.fps);
  p->set_stage(s.stage);
  out->set_error_code(s.error_code);
  out->set_error_message(s.error_message);
  out->set_created_unix(s.created_unix);
  out->set_started_unix(s.started_unix);
  out->set_finished_unix(s.finished_unix);
  out->set_queue_position(s.queue_position < 0 ? 0 : s.queue_position);
  out->set_has_ground_truth(s.has_ground_truth);
  out->set_mode(ToProto(s.mode));
}

JobSnapshot FromProto(const v1::Job& j) {
  JobSnapshot s;
  s.id = j.id();
  s.name = j.name();
  s.state = FromProto(j.state());
  s.mode = j.mode() == v1::MODE_STEREO ? slam::Mode::kStereo
                                      : j.mode() == v1::MODE_RGBD ? slam::Mode::kRgbd : slam::Mode::kMono;
  s.has_ground_truth = j.has_ground_truth();
  s.frames_total = j.progress().frames_total();
  s.frames_processed = j.progress().frames_processed();
  s.keyframes = j.progress().keyframes();
  s.fps = j.progress().fps();
  s.stage = j.progress().stage();
  s.error_code = j.error_code();
  s.error_message = j.error_message();
  s.created_unix = j.created_unix();
  s.started_unix = j.started_unix();
  s.finished_unix = j.finished_unix();
  s.queue_position = j.queue_position();
  return s;
}

v1::Pose ToProtoPose(double timestamp, const Eigen::Matrix4d& T_wc) {
  v1::Pose p;
  p.set_timestamp(timestamp);
  p.set_tx(T_wc(0, 3));
  p.set_ty(T_wc(1, 3));
  p.set_tz(T_wc(2, 3));
  const Eigen::Vector4d q = eval::QuaternionXyzwFromPose(T_wc);
  p.set_qx(q[0]);
  p.set_qy(q[1]);
  p.set_qz(q[2]);
  p.set_qw(q[3]);
  return p;
}

void AppendPoses(const eval::Trajectory& t, size_t first, google::protobuf::RepeatedPtrField<v1::Pose>* out) {
  for (size_t i = first; i < t.size(); ++i) {
    *out->Add() = ToProtoPose(i < t.timestamps.size() ? t.timestamps[i] : double(i), t.poses[i]);
  }
}

Eigen::Matrix4d FromProtoPose(const v1::Pose& p, const std::string& what) {
  const double v[8] = {p.timestamp(), p.tx(), p.ty(), p.tz(), p.qx(), p.qy(), p.qz(), p.qw()};
  for (double x : v) {
    if (!std::isfinite(x)) throw InvalidArgument(what + ": non-finite value");
  }
  if (p.qx() == 0 && p.qy() == 0 && p.qz() == 0 && p.qw() == 0) throw InvalidArgument(what + ": zero quaternion");
  return eval::PoseFromTranslationQuaternion(Eigen::Vector3d(p.tx(), p.ty(), p.tz()), p.qx(), p.qy(), p.qz(),
                                             p.qw());
}

void ToProto(const JobOutcome& o, v1::Result* out) {
  AppendPoses(o.trajectory, 0, out->mutable_trajectory());
  out->set_evaluated(o.evaluated);
  out->set_run_seconds(o.run_seconds);
  out->set_point_cloud_ply(o.point_cloud_ply);
  out->set_evaluation_note(o.evaluation_note);
  if (!o.evaluated) return;
  const eval::EvalReport& r = o.report;
  for (const eval::MetricResult& m : r.metrics) {
    auto* pm = out->add_metrics();
    pm->set_name(m.name);
    pm->set_title(m.title);
    pm->set_unit(m.unit);
    auto* s = pm->mutable_stats();
    s->set_count(int64_t(m.stats.count));
    s->set_rmse(m.stats.rmse);
    s->set_mean(m.stats.mean);
    s->set_median(m.stats.median);
    s->set_std(m.stats.std);
    s->set_min(m.stats.min);
    s->set_max(m.stats.max);
    s->set_sse(m.stats.sse);
  }
  auto* a = out->mutable_alignment();
  a->set_method(eval::ToString(r.alignment_method));
  Eigen::Quaterniond q(r.alignment.R);
  q.normalize();
  a->set_qx(q.x());
  a->set_qy(q.y());
  a->set_qz(q.z());
  a->set_qw(q.w());
  a->set_tx(r.alignment.t.x());
  a->set_ty(r.alignment.t.y());
  a->set_tz(r.alignment.t.z());
  a->set_scale(r.alignment.s);
  out->set_scale(r.alignment.s);
  out->set_associated_poses(int(r.association.size()));
  out->set_report_markdown(eval::FormatReport(r, eval::ReportFormat::kMarkdown));
}

}  // namespace server
}  // namespace d3flow
