// Conversions between d3flow.v1 messages and the server's own types (snapshots, trajectories, reports).
#pragma once

#include "d3flow/v1/evaluation.pb.h"
#include "server/job_manager.h"

namespace d3flow {
namespace server {

v1::JobState ToProto(JobState s);
JobState FromProto(v1::JobState s);  // UNSPECIFIED -> kQueued
v1::Mode ToProto(slam::Mode m);
void ToProto(const JobSnapshot& s, v1::Job* out);
JobSnapshot FromProto(const v1::Job& j);

// poses[first ...] of a T_wc trajectory -> Pose messages.
void AppendPoses(const eval::Trajectory& t, size_t first, google::protobuf::RepeatedPtrField<v1::Pose>* out);
v1::Pose ToProtoPose(double timestamp, const Eigen::Matrix4d& T_wc);
// Throws InvalidArgument naming `what` for a non-finite value or a zero quaternion.
Eigen::Matrix4d FromProtoPose(const v1::Pose& p, const std::string& what);

void ToProto(const JobOutcome& o, v1::Result* out);

}  // namespace server
}  // namespace d3flow
