// `d3flow submit <dataset> --server host:port`: stream a sequence to `d3flow serve`, watch the job, print the
// ATE/RPE table and write the trajectory (TUM), a top-down plot and the point cloud when the runner made one.
// d3flow-cli-requires: d3flow_server d3flow_dataloader
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "common/error.h"
#include "common/progress.h"
#include "dataloader/readers.h"
#include "evaluator/ape_rpe.h"
#include "server/client.h"
#include "server/trajectory_plot.h"

namespace d3flow {
namespace cli {
namespace {

struct SubmitArgs {
  std::string dataset, layout = "auto", mode = "mono";
  server::ClientOptions client;
  server::SubmitSpec spec;
  std::vector<std::string> options;
  std::string out = "trajectory.txt", plot, ply;
  bool no_gt = false, quiet = false;
};

// The sequence folder to send and its layout (data::FindSequencesOfAnyKind): exactly one sequence, else an error
// naming what was found.
std::pair<data::DatasetKind, std::string> DetectLayout(const std::string& dir, const std::string& layout) {
  const data::FoundSequences f = data::FindSequencesOfAnyKind(dir, layout);
  if (f.dirs.size() == 1) return {f.kind, f.dirs[0].path};
  std::string names;
  for (size_t i = 0; i < f.dirs.size() && i < 4; ++i) names += (i ? ", " : "") + f.dirs[i].name;
  throw InvalidArgument(dir + ": holds " + std::to_string(f.dirs.size()) + " " + data::DatasetKindName(f.kind) +
                        " sequences (" + names + (f.dirs.size() > 4 ? ", ..." : "") + "); submit one folder");
}

int RunSubmit(SubmitArgs a) {
  if (a.mode == "mono")
    a.spec.mode = slam::Mode::kMono;
  else if (a.mode == "stereo")
    a.spec.mode = slam::Mode::kStereo;
  else if (a.mode == "rgbd")
    a.spec.mode = slam::Mode::kRgbd;
  else
    throw InvalidArgument(OptionError("submit", "--mode", a.mode, "mono | stereo | rgbd"));
  for (const std::string& kv : a.options) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) throw InvalidArgument(OptionError("submit", "--option", kv, "key=value"));
    a.spec.options[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  a.spec.send_ground_truth = !a.no_gt;
  const auto [kind, seq_dir] = DetectLayout(a.dataset, a.layout);
  const data::Sequence seq = data::ReadSequence(kind, seq_dir);
  server::EvaluationClient client(a.client);

  const int n = a.spec.max_frames > 0 ? std::min(a.spec.max_frames, seq.num_frames) : seq.num_frames;
  server::JobSnapshot job;
  {
    ProgressBar bar("upload", n, !a.quiet);
    job = client.Submit(seq, a.spec, [&](int done, int) { bar.Update(done); });
    bar.Finish(job.id);
  }
  std::printf("submit: %s (%d frames, %dx%d, %s) -> job %s\n", seq.name.c_str(), n, seq.width, seq.height,
              a.mode.c_str(), job.id.c_str());
  std::fflush(stdout);
  double last_fps = 0;  // the last Progress.fps of WatchJob while frames were processed (issue 18 item 4)
  int last_fps_frames = 0;
  {
    ProgressBar bar("slam", n, !a.quiet);
    job = client.Watch(job.id, false, [&](const server::JobSnapshot& s, const eval::Trajectory&) {
      if (s.frames_processed > 0 && s.fps > 0) last_fps = s.fps, last_fps_frames = s.frames_processed;
      char fps[32];
      std::snprintf(fps, sizeof(fps), "%.2f fps", s.fps);
      bar.Update(s.frames_processed, std::string(server::ToString(s.state)) + " " + s.stage + " " + fps);
    });
    bar.Finish(server::ToString(job.state));
  }
  if (job.state != server::JobState::kSucceeded) {
    std::fprintf(stderr, "d3flow submit: job %s %s: %s %s\n", job.id.c_str(), server::ToString(job.state),
                 job.error_code.c_str(), job.error_message.c_str());
    return job.state == server::JobState::kCancelled ? 5 : 6;
  }
  const server::ClientResult r = client.Result(job.id);
  eval::WriteTrajectory(a.out, r.trajectory, eval::TrajectoryFormat::kTum);
  std::printf("run: %.2f s on the server (%.2f frames/s)\n", r.run_seconds, r.run_seconds > 0 ? n / r.run_seconds : 0.0);
  std::printf("progress: last WatchJob Progress.fps %.2f at frame %d of %d\n", last_fps, last_fps_frames, n);
  if (r.evaluated) {
    std::printf("\nATE/RPE of job %s (%d poses associated, %s alignment, scale %.6f):\n\n", job.id.c_str(),
                r.associated_poses, r.alignment_method.c_str(), r.alignment.s);
    std::cout << r.report_markdown << "\n";
    const server::ClientMetric* ape = r.Find("ape_trans");
    if (ape) std::printf("ATE (RMSE) = %.6f m\n", ape->rmse);
  } else {
    std::printf("trajectory only: %s\n", r.evaluation_note.c_str());
  }
  std::printf("trajectory (TUM, camera->world): %s\n", a.out.c_str());
  if (!a.plot.empty()) {
    const eval::Trajectory est = eval::ApplyAlignment(r.trajectory, r.alignment);
    eval::Trajectory gt;
    if (r.evaluated && seq.has_gt_poses())
      gt = eval::TrajectoryFromPosesCw({seq.gt_poses.begin(), seq.gt_poses.begin() + n},
                                       {seq.timestamps.begin(), seq.timestamps.begin() + n});
    // Aligned to the ground truth: metres; otherwise the SLAM's unit (metres for stereo / RGB-D).
    server::WriteTrajectoryPlot(a.plot, est, gt.empty() ? nullptr : &gt, seq.name + " / " + job.id,
                                r.evaluated ? "m" : "SLAM unit");
    std::printf("plot: %s\n", a.plot.c_str());
  }
  if (!a.ply.empty()) {
    if (r.point_cloud_ply.empty()) {
      std::printf("point cloud: none (the server's runner returned no points)\n");
    } else {
      std::ofstream f(a.ply, std::ios::binary);
      f.write(r.point_cloud_ply.data(), std::streamsize(r.point_cloud_ply.size()));
      if (!f) throw IoError(a.ply, "cannot write the point cloud");
      std::printf("point cloud: %s\n", a.ply.c_str());
    }
  }
  return 0;
}

Registrar reg{"submit", [](CLI::App& app, CommandFn* fn) {
                auto a = std::make_shared<SubmitArgs>();
                auto* sub = app.add_subcommand("submit", "Submit a sequence to a `d3flow serve` and print its ATE");
                sub->add_option("dataset", a->dataset,
                                "Sequence folder (TartanAir, PointOdyssey, TUM RGB-D, EuRoC, KITTI or VKITTI2 layout)")
                    ->required();
                sub->add_option("--server", a->client.target, "host:port of the service")->required();
                sub->add_option("--token", a->client.token, "Bearer token");
                sub->add_option("--ca", a->client.ca_file, "CA certificate (PEM): use TLS");
                sub->add_option("--tls-name", a->client.tls_server_name, "Name expected in the server certificate");
                sub->add_option("--layout", a->layout,
                                "auto | tartanair | pointodyssey | tum | euroc | kitti | vkitti2")
                    ->capture_default_str();
                sub->add_option("--mode", a->mode, "mono | stereo | rgbd")->capture_default_str();
                sub->add_option("--align", a->spec.alignment, "none | se3 | sim3 | tartanair (default: sim3 mono)");
                sub->add_option("--rpe-delta", a->spec.rpe_delta, "RPE delta in frames (default 1)");
                sub->add_option("--frames", a->spec.max_frames, "Submit only the first N frames (0 = all)");
                sub->add_option("--option", a->options, "Runner option key=value (repeatable), e.g. preset=tartanair");
                sub->add_option("--idempotency-key", a->spec.idempotency_key, "Same key -> same job (retries)");
                sub->add_option("--deadline", a->spec.deadline_s, "Job run-time limit in seconds (0 = server's)");
                sub->add_option("--timeout", a->client.timeout_s, "Per-call client timeout (s)")->capture_default_str();
                sub->add_option("--out", a->out, "Trajectory output (TUM)")->capture_default_str();
                sub->add_option("--plot", a->plot, "Also write a top-down trajectory plot (PNG)");
                sub->add_option("--ply", a->ply, "Also write the point cloud (PLY) when the runner returns one");
                sub->add_flag("--no-gt", a->no_gt, "Do not send the ground truth (no ATE)");
                sub->add_flag("--quiet", a->quiet, "No progress bars");
                sub->callback([fn, a] { *fn = [a] { return RunSubmit(*a); }; });
              }};

}  // namespace
}  // namespace cli
}  // namespace d3flow
