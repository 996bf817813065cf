// EvaluationClient: the client library of `d3flow submit` -- stream a data::Sequence to an EvaluationService,
// watch the job, fetch the result. Errors come back as ServiceError carrying the server's status code.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/geometry/align.h"
#include "dataloader/sequence.h"
#include "evaluator/trajectory.h"
#include "server/job_manager.h"
#include "server/status.h"

namespace d3flow {
namespace server {

struct ClientOptions {
  std::string target;   // host:port
  std::string token;    // bearer token ("" = none)
  std::string ca_file;  // PEM CA certificate -> TLS; "" = plaintext
  std::string tls_server_name;  // override of the name checked in the server certificate ("" = host of target)
  double timeout_s = 3600;      // per call (Submit, Watch)
  void Validate() const;        // InvalidArgument naming ClientOptions::<field>
};

struct SubmitSpec {
  slam::Mode mode = slam::Mode::kMono;
  bool send_ground_truth = true;      // when the sequence has GT poses
  std::string alignment;              // "" = server default (sim3 for mono, se3 otherwise)
  double rpe_delta = 0;
  std::map<std::string, std::string> options;
  std::string idempotency_key;
  double deadline_s = 0;
  double depth_scale = 1000;          // rgbd: PNG value = depth_m * depth_scale
  int max_frames = 0;                 // > 0: submit only the first max_frames frames
};

struct ClientMetric {
  std::string name, title, unit;
  size_t count = 0;
  double rmse = 0, mean = 0, median = 0, std = 0, min = 0, max = 0;
};

struct ClientResult {
  JobSnapshot job;
  eval::Trajectory trajectory;  // T_wc per frame
  bool evaluated = false;
  std::vector<ClientMetric> metrics;
  std::string alignment_method;
  geo::Sim3Alignment alignment;
  int associated_poses = 0;
  std::string report_markdown;
  double run_seconds = 0;
  std::string point_cloud_ply;  // PLY bytes, empty when the runner made none
  std::string evaluation_note;  // why !evaluated
  const ClientMetric* Find(const std::string& name) const;  // null when absent
};

class EvaluationClient {
 public:
  explicit EvaluationClient(const ClientOptions& options);  // throws InvalidArgument / IoError (CA file)
  ~EvaluationClient();

  // grpc.health.v1 Check of `service` ("" = the whole server); "SERVING", "NOT_SERVING", ... or throws.
  std::string Health(const std::string& service = "");
  // Streams the sequence (header + one PNG-encoded frame per message); on_frame(sent, total) after each frame.
  // Returns the job. Throws ServiceError with the server's code.
  JobSnapshot Submit(const data::Sequence& seq, const SubmitSpec& spec,
                     const std::function<void(int, int)>& on_frame = {});
  // WatchJob until the job is final; on_update(job, poses so far). Returns the final snapshot.
  JobSnapshot Watch(const std::string& id, bool include_poses,
                    const std::function<void(const JobSnapshot&, const eval::Trajectory&)>& on_update = {});
  JobSnapshot Get(const std::string& id);
  JobSnapshot Cancel(const std::string& id);
  std::vector<JobSnapshot> List(int page_size = 0);
  ClientResult Result(const std::string& id);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace server
}  // namespace d3flow
