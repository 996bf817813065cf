// MakeSlamJobRunner for builds without the SLAM system (no core/slam or evaluator/slam_runner.h): no runner, so
// `d3flow serve` starts, reports itself NOT_SERVING for d3flow.v1.EvaluationService and Submit says UNAVAILABLE.
#include "server/job_runner.h"

namespace d3flow {
namespace server {

std::shared_ptr<JobRunner> MakeSlamJobRunner(const std::map<std::string, std::string>&, std::string* why) {
  *why = "this build has no SLAM runner (configure with core part 'slam' and evaluator/slam_runner.h)";
  return nullptr;
}

}  // namespace server
}  // namespace d3flow
