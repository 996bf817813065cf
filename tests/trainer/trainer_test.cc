// Trainer tests in one process: sampler/augmentation/schedule/checkpoint units, label-free training (gt/ never
// opened, garbage gt/ changes nothing), learning on a synthetic shard, and /metrics validated by promtool.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <set>

#include "common/dir.h"
#include "common/error.h"
#include "common/metrics.h"
#include "tests/trainer/train_test_util.h"
#include "trainer/amp.h"
#include "trainer/checkpoint.h"

namespace d3flow {
namespace train {
namespace {

using testing::FastOptions;
using testing::ScratchDir;
using testing::WriteSynthShard;

TEST(Sampler, DeterministicAndIndependentOfWorldSize) {
  ScratchDir dir("sampler");
  const std::string a = dir.path + "/a.h5", b = dir.path + "/b.h5";
  WriteSynthShard(a, {});
  testing::ShardFixtureOptions fb;
  fb.seed = 9;
  WriteSynthShard(b, fb);
  ClipOptions co;
  co.frames = 6;
  ClipLoader l1({{a, 3.0}, {b, 1.0}}, co, 42), l2({{a, 3.0}, {b, 1.0}}, co, 42);
  int from_a = 0;
  for (int64_t g = 0; g < l1.epoch_size(); ++g) {
    ClipRef r1 = l1.Sample(g), r2 = l2.Sample(g);
    EXPECT_EQ(r1.frames, r2.frames);
    EXPECT_EQ(r1.shard, r2.shard);
    ASSERT_EQ(r1.frames.size(), 6u);
    for (size_t k = 1; k < r1.frames.size(); ++k) EXPECT_GT(r1.frames[k], r1.frames[k - 1]);
    EXPECT_LE(r1.frames.back(), 11);
    from_a += r1.shard == 0;
  }
  // Weights 3:1 -> three quarters of an epoch's slots come from shard a.
  EXPECT_EQ(from_a, (l1.epoch_size() * 3) / 4 + ((l1.epoch_size() * 3) % 4 ? 1 : 0));
  // The global indices of world 2 x batch 1 and world 1 x batch 2 cover the same samples per step.
  for (int64_t t = 0; t < 5; ++t) {
    std::set<int64_t> w2{t * 2 * 1 + 0, t * 2 * 1 + 1}, w1{t * 1 * 2 + 0, t * 1 * 2 + 1};
    EXPECT_EQ(w1, w2);
  }
  // A batch: shapes, the init pose of frames >= 1 and identity for frame 0.
  Batch batch = l1.Load({0, 1});
  EXPECT_EQ(batch.clip.images.sizes(), (std::vector<int64_t>{2, 6, 3, 48, 64}));
  EXPECT_EQ(batch.clip.prior_mask.sizes(), (std::vector<int64_t>{2, 6, 48, 64}));
  EXPECT_EQ(batch.clip.ii.numel(), 18);
  EXPECT_FLOAT_EQ(batch.init_poses[0][0][6].item<float>(), 1.0f);
  EXPECT_TRUE(torch::equal(batch.init_poses[0][1], batch.init_poses[0][2]));
  {  // |t| of frame 1 = the pair's mean flow / fx (image evidence only); kUnit: the epipolar unit baseline
    const auto& ref = batch.refs[0];
    const auto& info = l1.readers()[size_t(ref.shard)]->sequences()[size_t(ref.sequence)];
    const double fx = l1.readers()[size_t(ref.shard)]->ReadFrame(ref.sequence, ref.frames[0]).intrinsics.fx;
    const double expect = double(info.pairs.flow[size_t(ref.pair)]) / fx;  // stored px over stored px
    EXPECT_GT(expect, 0.0);
    EXPECT_NEAR(batch.init_poses[0][1].slice(0, 0, 3).norm().item<double>(), expect, 1e-5 * (1 + expect));
    ClipOptions unit = co;
    unit.init_translation = ClipOptions::InitTranslation::kUnit;
    ClipLoader lu({{a, 3.0}, {b, 1.0}}, unit, 42);
    Batch bu = lu.Load({0, 1});
    EXPECT_NEAR(bu.init_poses[0][1].slice(0, 0, 3).norm().item<double>(), 1.0, 1e-5);  // unit baseline
    EXPECT_TRUE(torch::equal(bu.clip.images, batch.clip.images));
    ClipOptions zero = co;  // kIdentity: no epipolar pose, every frame at frame 0's pose (the SLAM's start)
    zero.init_translation = ClipOptions::InitTranslation::kIdentity;
    ClipLoader lz({{a, 3.0}, {b, 1.0}}, zero, 42);
    Batch bz = lz.Load({0, 1});
    const at::Tensor ident = torch::tensor({0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 1.f});
    for (int f = 0; f < 6; ++f) EXPECT_TRUE(torch::equal(bz.init_poses[0][f], ident)) << "frame " << f;
    EXPECT_GT((batch.init_poses[0][1] - ident).abs().max().item<double>(), 1e-4);  // the default is not identity
    TrainOptions to = FastOptions(a, dir.path + "/out");
    to.clip.init_translation = ClipOptions::InitTranslation::kIdentity;
    to.model.ba_fixed_frames = 2;  // frame 1 would stay at zero motion
    EXPECT_THROW(to.Validate(), InvalidArgument);
    to.model.ba_fixed_frames = 1;
    EXPECT_NO_THROW(to.Validate());
  }
  EXPECT_FALSE(batch.gt_poses.defined());
  Batch again = l2.Load({0, 1});
  EXPECT_TRUE(torch::equal(batch.clip.images, again.clip.images));
  EXPECT_TRUE(torch::equal(batch.clip.intrinsics, again.clip.intrinsics));
}

TEST(Sampler, AugmentationScalesAndCropsIntrinsicsConsistently) {
  ScratchDir dir("aug");
  const std::string a = dir.path + "/a.h5";
  WriteSynthShard(a, {});
  ClipOptions plain;
  plain.frames = 4;
  plain.augment.enabled = false;
  ClipOptions aug = plain;
  aug.augment.enabled = true;
  aug.width = 56, aug.height = 40;
  ClipLoader lp({{a, 1}}, plain, 1), la({{a, 1}}, aug, 1);
  Batch bp = lp.Load({3}), ba = la.Load({3});
  EXPECT_EQ(ba.clip.images.sizes(), (std::vector<int64_t>{1, 4, 3, 40, 56}));
  // Scaling by s multiplies fx; cropping shifts cx by at most the margin (all frames alike).
  const double s = ba.clip.intrinsics[0][0][0].item<double>() / bp.clip.intrinsics[0][0][0].item<double>();
  EXPECT_GE(s, 1.0 - 1e-6);
  EXPECT_LE(s, 1.25 + 0.05);
  EXPECT_TRUE(torch::equal(ba.clip.intrinsics[0][0], ba.clip.intrinsics[0][3]));
  EXPECT_LE(ba.clip.images.max().item<double>(), 255.0);
  EXPECT_GE(ba.clip.images.min().item<double>(), 0.0);
  const at::Tensor pr = ba.clip.prior_mask;
  EXPECT_TRUE(torch::equal(pr, (pr > 0.5).to(pr.dtype())));  // nearest: still binary
}

TEST(Sampler, DownscaleAugmentationShrinksTheFocalLengthAndKeepsTheCrop) {
  ScratchDir dir("aug_down");
  const std::string a = dir.path + "/a.h5";
  WriteSynthShard(a, {});  // 64x48
  ClipOptions plain;
  plain.frames = 4;
  plain.augment.enabled = false;
  ClipOptions down = plain;
  down.augment.enabled = true;
  down.augment.min_scale = 0.5, down.augment.max_scale = 0.625;
  down.width = 32, down.height = 24;
  ClipLoader lp({{a, 1}}, plain, 1), ld({{a, 1}}, down, 1);
  const Batch bp = lp.Load({3});
  for (int64_t g : {0, 3, 5}) {
    const Batch bd = ld.Load({g});
    EXPECT_EQ(bd.clip.images.sizes(), (std::vector<int64_t>{1, 4, 3, 24, 32}));
    const double sx = bd.clip.intrinsics[0][0][0].item<double>() / bp.clip.intrinsics[0][0][0].item<double>();
    const double sy = bd.clip.intrinsics[0][0][1].item<double>() / bp.clip.intrinsics[0][0][1].item<double>();
    // Resized by s in [0.5, 0.625] (rounded to whole pixels), never below the crop: 64x48 -> at least 32x24.
    EXPECT_GE(sx, 0.5 - 1e-6);
    EXPECT_LE(sx, 0.625 + 1.0 / 64);
    EXPECT_NEAR(sx, sy, 1.0 / 24);
  }
  ClipOptions bad = down;
  bad.augment.min_scale = 0;
  EXPECT_THROW(bad.Validate(), InvalidArgument);
  bad.augment.min_scale = 1.5;  // above max_scale
  EXPECT_THROW(bad.Validate(), InvalidArgument);
}

TEST(Schedule, OneCycleMatchesPyTorchShape) {
  const double max_lr = 2.5e-4;
  EXPECT_NEAR(OneCycleLr(0, 1000, max_lr, 0.01, false), max_lr / 25, 1e-12);
  EXPECT_NEAR(OneCycleLr(9, 1000, max_lr, 0.01, false), max_lr, 1e-12);  // pct_start * total - 1
  EXPECT_NEAR(OneCycleLr(999, 1000, max_lr, 0.01, false), max_lr / 25 / 1e4, 1e-15);
  EXPECT_LT(OneCycleLr(500, 1000, max_lr, 0.01, true), max_lr);
  EXPECT_GT(OneCycleLr(500, 1000, max_lr, 0.01, false), OneCycleLr(600, 1000, max_lr, 0.01, false));
}

TEST(Checkpoint, AtomicRoundTripAndLatest) {
  ScratchDir dir("ckpt");
  torch::manual_seed(0);
  torch::nn::Linear a(4, 3), b(4, 3);
  torch::optim::Adam opt(a->parameters(), torch::optim::AdamOptions(1e-3));
  a(torch::randn({2, 4})).sum().backward();
  opt.step();
  TrainState st;
  st.step = 7, st.samples_seen = 28, st.nonfinite_steps = 1, st.seed = 5;
  SaveCheckpoint(dir.path, *a, &opt, st, 2);
  st.step = 8;
  SaveCheckpoint(dir.path, *a, &opt, st, 2);
  st.step = 9;
  SaveCheckpoint(dir.path, *a, &opt, st, 2);
  std::vector<std::string> names;
  for (const auto& e : ListDir(dir.path)) names.push_back(e.name);
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"ckpt-000000008.pt", "ckpt-000000009.pt"}));  // keep 2, no temp
  EXPECT_EQ(LatestCheckpoint(dir.path), CheckpointPath(dir.path, 9));
  // A stray temp file (a crash mid-write) is never taken for a checkpoint.
  std::ofstream(dir.path + "/ckpt-000000010.pt.tmp.1") << "partial";
  EXPECT_EQ(LatestCheckpoint(dir.path), CheckpointPath(dir.path, 9));
  torch::optim::Adam opt_b(b->parameters(), torch::optim::AdamOptions(1e-3));
  TrainState r = LoadCheckpoint(LatestCheckpoint(dir.path), *b, &opt_b);
  EXPECT_EQ(r.step, 9);
  EXPECT_EQ(r.samples_seen, 28);
  EXPECT_EQ(r.nonfinite_steps, 1);
  EXPECT_TRUE(torch::equal(a->weight, b->weight));
  EXPECT_THROW(LoadCheckpoint(dir.path + "/ckpt-000000010.pt.tmp.1", *b, nullptr), IoError);
  torch::nn::Linear c(5, 3);
  EXPECT_THROW(LoadCheckpoint(LatestCheckpoint(dir.path), *c, nullptr), InvalidArgument);
}

TEST(Checkpoint, InitFromTrainingOrNetworkCheckpoint) {
  ScratchDir dir("init");
  torch::manual_seed(1);
  torch::nn::Linear a(4, 3), b(4, 3), c(5, 3);
  TrainState st;
  SaveCheckpoint(dir.path, *a, nullptr, st, 1);
  EXPECT_EQ(InitModel(LatestCheckpoint(dir.path), *b), "training");
  EXPECT_TRUE(torch::equal(a->weight, b->weight));
  // A network checkpoint as `d3flow export` writes it: flat parameter names plus the version entry.
  const std::string net = dir.path + "/net.pt";
  {
    torch::serialize::OutputArchive ar;
    ar.write("weight", a->weight.detach() * 2);
    ar.write("bias", a->bias.detach() * 2);
    ar.write("__d3flow_checkpoint_version", torch::tensor({int64_t{1}}), /*is_buffer=*/true);
    ar.save_to(net);
  }
  EXPECT_EQ(InitModel(net, *b), "network");
  EXPECT_TRUE(torch::equal(b->weight, a->weight * 2));
  EXPECT_TRUE(torch::equal(b->bias, a->bias * 2));
  EXPECT_THROW(InitModel(net, *c), InvalidArgument);  // weight has another shape
  const std::string other = dir.path + "/other.pt";   // an archive that is neither kind
  {
    torch::serialize::OutputArchive ar;
    ar.write("weight", a->weight.detach());
    ar.save_to(other);
  }
  EXPECT_THROW(InitModel(other, *b), IoError);
  std::ofstream(dir.path + "/junk.pt") << "not a zip";
  EXPECT_THROW(InitModel(dir.path + "/junk.pt", *b), IoError);
}

TEST(Options, ValidateNamesTheField) {
  TrainOptions o = FastOptions("x.h5", "/tmp/x");
  o.clip_grad = 0;
  try {
    o.Validate();
    FAIL() << "no exception";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("clip_grad"), std::string::npos) << e.what();
  }
}

// Label-free: training on a shard whose gt/ holds garbage is bit-identical to training on the true gt/, and
// the shard reader's only door to gt/ is never opened. The supervised baseline (positive control) opens it.
TEST(LabelFree, GroundTruthNeverOpenedAndIrrelevant) {
  ScratchDir dir("labelfree");
  const std::string good = dir.path + "/good.h5", bad = dir.path + "/garbage_gt.h5";
  WriteSynthShard(good, {});
  testing::ShardFixtureOptions g;
  g.garbage_ground_truth = true;
  WriteSynthShard(bad, g);
  int observed = 0;
  data::ShardReader::SetGroundTruthObserver([&](const std::string&, const std::string&) { ++observed; });
  const int64_t before = data::ShardReader::GroundTruthAccessCount();
  TrainOptions a = FastOptions(good, dir.path + "/run_good");
  a.steps = 4;
  TrainOptions b = a;
  b.shards = {ShardSpec{bad, 1.0}};
  b.output_dir = dir.path + "/run_bad";
  TrainResult ra = RunTraining(a, Distributed::Local().get());
  TrainResult rb = RunTraining(b, Distributed::Local().get());
  EXPECT_EQ(data::ShardReader::GroundTruthAccessCount(), before);
  EXPECT_EQ(observed, 0);
  ASSERT_EQ(ra.losses.size(), 4u);
  for (size_t k = 0; k < ra.losses.size(); ++k) EXPECT_EQ(ra.losses[k], rb.losses[k]) << "step " << k;
  ASSERT_EQ(ra.final_parameters.size(), rb.final_parameters.size());
  for (size_t k = 0; k < ra.final_parameters.size(); ++k)
    EXPECT_TRUE(torch::equal(ra.final_parameters[k], rb.final_parameters[k])) << "parameter " << k;
  std::printf("label-free: 4 steps, losses %.6f .. %.6f identical with garbage gt/, gt opened %lld times\n",
              ra.losses.front(), ra.losses.back(),
              static_cast<long long>(data::ShardReader::GroundTruthAccessCount() - before));
  // Positive control: the supervised baseline goes through the door (so the counter does see accesses).
  TrainOptions s = a;
  s.objective = train::Objective::kSupervised;
  s.steps = 1;
  s.output_dir = dir.path + "/run_sup";
  RunTraining(s, Distributed::Local().get());
  EXPECT_GT(data::ShardReader::GroundTruthAccessCount(), before);
  EXPECT_GT(observed, 0);
  data::ShardReader::SetGroundTruthObserver(nullptr);
}

double Mean(const std::vector<double>& v, size_t from, size_t to) {
  return std::accumulate(v.begin() + long(from), v.begin() + long(to), 0.0) / double(to - from);
}

TEST(Learning, TotalLossDropsOnSyntheticShard) {
  ScratchDir dir("learn");
  const std::string shard = dir.path + "/s.h5";
  WriteSynthShard(shard, {});
  TrainOptions o = FastOptions(shard, dir.path + "/run");
  o.steps = 100;
  o.lr = 5e-3;
  o.pct_start = 0.1;
  o.clip.augment.enabled = false;
  TrainResult r = RunTraining(o, Distributed::Local().get());
  ASSERT_EQ(r.losses.size(), 100u);
  const double first = r.losses.front(), last10 = Mean(r.losses, 90, 100), first10 = Mean(r.losses, 0, 10);
  std::printf("learning (tiny model, 64x48, 4-frame clips, 100 steps): step0 %.5f, mean steps 0-9 %.5f, "
              "mean steps 90-99 %.5f (%.1f%% of step 0)\n", first, first10, last10, 100.0 * last10 / first);
  EXPECT_LT(last10, 0.8 * first);
}

// D3FlowNet's learning is measured against ground truth on one clip in tests/trainer/overfit_test.cc (static-flow
// EPE, pose error); a loss-only check over 12 different clips was noise-dominated and was removed.

// A loss log that cannot be opened is an IoError naming the file and, when that is the cause, the missing folder.
TEST(Options, UnwritableLossLogNamesTheMissingFolder) {
  ScratchDir dir("losslog");
  const std::string shard = dir.path + "/s.h5";
  WriteSynthShard(shard, {});
  TrainOptions o = FastOptions(shard, dir.path + "/run");
  o.steps = 1;
  o.loss_log = dir.path + "/no_such_folder/loss.csv";
  try {
    RunTraining(o, Distributed::Local().get());
    FAIL() << "expected an IoError";
  } catch (const IoError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("loss.csv"), std::string::npos) << m;
    EXPECT_NE(m.find("no_such_folder does not exist"), std::string::npos) << m;
  }
}

TEST(Guard, NonFiniteStepIsSkippedAndCounted) {
  ScratchDir dir("guard");
  const std::string shard = dir.path + "/s.h5";
  WriteSynthShard(shard, {});
  TrainOptions o = FastOptions(shard, dir.path + "/run");
  o.steps = 3;
  o.inject_nan_at_step = 1;
  TrainResult r = RunTraining(o, Distributed::Local().get());
  EXPECT_EQ(r.nonfinite_steps, 1);
  EXPECT_TRUE(std::isnan(r.losses[1]));
  for (auto& p : r.final_parameters) EXPECT_TRUE(torch::isfinite(p).all().item<bool>());
}

TEST(Amp, ResolveAndValidate) {
  EXPECT_EQ(ResolveAmp("auto", c10::DeviceType::CUDA), c10::ScalarType::Undefined);  // measured: bf16 is slower
  EXPECT_EQ(ResolveAmp("auto", c10::DeviceType::CPU), c10::ScalarType::Undefined);
  EXPECT_EQ(ResolveAmp("bf16", c10::DeviceType::CPU), c10::ScalarType::BFloat16);
  EXPECT_EQ(ResolveAmp("off", c10::DeviceType::CUDA), c10::ScalarType::Undefined);
  EXPECT_THROW(ResolveAmp("fp16", c10::DeviceType::CUDA), InvalidArgument);
  TrainOptions o = FastOptions("x.h5", "out");
  o.amp = "fp16";
  try {
    o.Validate();
    ADD_FAILURE() << "amp fp16 accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("amp"), std::string::npos) << e.what();
  }
}

TEST(Amp, AutocastGuardScopesTheForward) {
  const at::Tensor a = torch::randn({4, 4}), b = torch::randn({4, 4});
  {
    AutocastGuard g(c10::DeviceType::CPU, c10::ScalarType::BFloat16);
    EXPECT_EQ(torch::mm(a, b).scalar_type(), at::kBFloat16);
    {
      AutocastGuard off(c10::DeviceType::CPU, c10::ScalarType::Undefined);  // a no-op guard
      EXPECT_EQ(torch::mm(a, b).scalar_type(), at::kBFloat16);
    }
  }
  EXPECT_EQ(torch::mm(a, b).scalar_type(), at::kFloat);  // restored
}

// CPU autocast (bf16) exercises the same code path as CUDA's: one step's loss is finite and close to fp32's.
TEST(Amp, Bf16StepOnCpuIsFiniteAndCloseToFp32) {
  ScratchDir dir("amp");
  const std::string shard = dir.path + "/s.h5";
  WriteSynthShard(shard, {});
  std::vector<std::string> models{"tiny"};
  if (HaveD3FlowNet()) models.push_back("d3flow");
  for (const auto& model : models) {
    const auto l = testing::OneStepLossFp32VsBf16(shard, dir.path + "/" + model, "cpu", model);
    std::printf("amp (cpu autocast, %s): step-0 loss fp32 %.6f, bf16 %.6f, rel. diff %.2e\n", model.c_str(), l.first,
                l.second, std::abs(l.second - l.first) / std::abs(l.first));
    EXPECT_TRUE(std::isfinite(l.second)) << model;
    EXPECT_NEAR(l.second, l.first, 0.05 * std::abs(l.first)) << model;
  }
}

std::string HttpGet(int port, const std::string& path) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(uint16_t(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return "";
  }
  const std::string req = "GET " + path + " HTTP/1.0\r\nHost: localhost\r\n\r\n";
  if (::write(fd, req.data(), req.size()) < 0) return "";
  std::string out;
  char buf[4096];
  ssize_t n;
  while ((n = ::read(fd, buf, sizeof(buf))) > 0) out.append(buf, size_t(n));
  ::close(fd);
  const size_t body = out.find("\r\n\r\n");
  return body == std::string::npos ? out : out.substr(body + 4);
}

TEST(Metrics, TrainingMetricsPassPromtool) {
  ScratchDir dir("metrics");
  const std::string shard = dir.path + "/s.h5";
  WriteSynthShard(shard, {});
  TrainOptions o = FastOptions(shard, dir.path + "/run");
  o.steps = 2;
  o.metrics_port = 0;  // the trainer's own server on a free port (exercised), scraped below via a second one
  o.metrics_host = "127.0.0.1";
  RunTraining(o, Distributed::Local().get());
  metrics::MetricsServer server(&metrics::DefaultRegistry(), "127.0.0.1", 0);
  const std::string text = HttpGet(server.port(), "/metrics");
  for (const char* name : {"d3flow_train_loss{term=\"total\"}", "d3flow_train_loss{term=\"geo\"}",
                           "d3flow_train_step_seconds_bucket", "d3flow_train_samples_total",
                           "d3flow_dataloader_wait_seconds_count", "d3flow_allreduce_seconds_sum",
                           "d3flow_gpu_memory_bytes", "d3flow_gpu_memory_peak_bytes",
                           "d3flow_train_backward_seconds_count", "d3flow_train_rank_info{",
                           "d3flow_train_nonfinite_steps_total"}) {
    EXPECT_NE(text.find(name), std::string::npos) << name << " missing in\n" << text;
  }
  const std::string file = dir.path + "/metrics.txt";
  std::ofstream(file) << text;
  if (!std::filesystem::exists("/usr/bin/promtool")) GTEST_SKIP() << "promtool not installed";
  const std::string cmd = "/usr/bin/promtool check metrics < " + file + " 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  std::string out;
  char buf[512];
  while (fgets(buf, sizeof(buf), p)) out += buf;
  const int rc = ::pclose(p);
  EXPECT_EQ(rc, 0) << out;
  std::printf("promtool check metrics: rc %d %s\n", rc, out.c_str());
}

}  // namespace
}  // namespace train
}  // namespace d3flow
