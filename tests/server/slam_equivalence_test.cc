// The product runner through the service gives what the SLAM runner gives directly (`d3flow eval`'s call,
// eval::RunSequence): same trajectory, same ATE/RPE, for a synthetic dynamic sequence with GT submitted over gRPC
// to a real server at 127.0.0.1. Fixed weights: a seeded D3FlowNet saved as a checkpoint (an untrained network is
// enough for the equivalence; accuracy is the benchmarks' business).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "core/net/d3flow_net.h"
#include "core/net/weights.h"
#include "evaluator/slam_runner.h"
#include "server/slam_job_runner.h"
#include "tests/server/test_util.h"

namespace d3flow {
namespace server {
namespace testing {
namespace {

TEST(SlamEquivalenceTest, ServiceMatchesDirectRun) {
  torch::manual_seed(0);
  const std::string weights = ::testing::TempDir() + "/d3flow_equiv_" + std::to_string(::getpid()) + ".pt";
  {
    net::D3FlowNetOptions no;
    no.alt_corr = true;
    no.upsample = false;
    net::D3FlowNet model(no);
    net::SaveCheckpoint(model, weights);
  }
  const data::Sequence seq = SynthSequence(12, 128, 96, /*dynamic_objects=*/1, /*seed=*/5);

  eval::SlamRunOptions direct;
  direct.weights = weights;
  direct.slam.mode = slam::Mode::kMono;
  direct.slam.device = "cpu";
  direct.rpe_delta = 1.0;
  const eval::SequenceRun run = eval::RunSequence(seq, direct);

  TestServer ts(LoopbackOptions(), std::make_shared<SlamJobRunner>(std::map<std::string, std::string>{
                                       {"weights", weights}, {"device", "cpu"}}));
  EvaluationClient client(ts.client_options());
  const JobSnapshot job = client.Watch(client.Submit(seq, SubmitSpec{}).id, false);
  ASSERT_EQ(job.state, JobState::kSucceeded) << job.error_code << ": " << job.error_message;
  const ClientResult r = client.Result(job.id);
  ASSERT_EQ(r.trajectory.size(), run.estimate.size());
  for (size_t i = 0; i < r.trajectory.size(); ++i) {
    EXPECT_NEAR(r.trajectory.timestamps[i], run.estimate.timestamps[i], 1e-12);
    EXPECT_LT((r.trajectory.poses[i] - run.estimate.poses[i]).norm(), 1e-6) << "frame " << i;
  }
  ASSERT_EQ(r.evaluated, run.evaluated) << r.evaluation_note << " / " << run.note;
  if (run.evaluated) {
    const ClientMetric* ape = r.Find("ape_trans");
    ASSERT_NE(ape, nullptr);
    EXPECT_NEAR(ape->rmse, run.ate_rmse, 1e-6 * std::max(1.0, run.ate_rmse));
    EXPECT_NEAR(r.Find("rpe_trans")->rmse, run.rpe_trans, 1e-6 * std::max(1.0, run.rpe_trans));
    EXPECT_NEAR(r.Find("rpe_rot")->rmse, run.rpe_rot_deg, 1e-6 * std::max(1.0, run.rpe_rot_deg));
  }
}

}  // namespace
}  // namespace testing
}  // namespace server
}  // namespace d3flow
