// Models the trainer can train: D3FlowNet (core/net) and a tiny convolutional stand-in for fast tests.
#include "trainer/model.h"

#include <torch/torch.h>

#include "common/error.h"
#include "core/geometry/lie.h"
#include "core/geometry/projective.h"
#include "trainer/amp.h"
#ifdef D3FLOW_TRAINER_HAS_NET
#include "core/net/d3flow_net.h"
#endif

namespace d3flow {
namespace train {

namespace nn = torch::nn;

void ModelOptions::Validate() const {
  D3FLOW_CHECK_OPTION(kind == "d3flow" || kind == "tiny", "ModelOptions", "kind", kind);
  D3FLOW_CHECK_OPTION(iters >= 1, "ModelOptions", "iters", std::to_string(iters));
  D3FLOW_CHECK_OPTION(ba_fixed_frames >= 1, "ModelOptions", "ba_fixed_frames", std::to_string(ba_fixed_frames));
}

c10::Device PickDevice(const std::string& device, int threads, int index) {
  if (threads > 0) torch::set_num_threads(threads);
  const bool cuda = device == "cuda" || (device == "auto" && torch::cuda::is_available());
  if (device == "cuda" && !torch::cuda::is_available()) throw InvalidArgument("--device cuda: no CUDA device");
  return cuda ? c10::Device(c10::kCUDA, c10::DeviceIndex(index)) : c10::Device(c10::kCPU);
}

bool HaveD3FlowNet() {
#ifdef D3FLOW_TRAINER_HAS_NET
  return true;
#else
  return false;
#endif
}

namespace {

// Per-frame disparity, per-frame pose residual (frames >= 2, relative to frame 0) and per-edge dynamic flow +
// mask logits from plain convolutions at full resolution: same outputs as D3FlowNet, ~5k parameters.
struct TinyNetImpl : nn::Module {
  TinyNetImpl() {
    d1 = register_module("d1", nn::Conv2d(nn::Conv2dOptions(3, 16, 3).padding(1)));
    d2 = register_module("d2", nn::Conv2d(nn::Conv2dOptions(16, 1, 3).padding(1)));
    p1 = register_module("p1", nn::Conv2d(nn::Conv2dOptions(6, 16, 3).stride(2).padding(1)));
    p2 = register_module("p2", nn::Conv2d(nn::Conv2dOptions(16, 16, 3).stride(2).padding(1)));
    pl = register_module("pl", nn::Linear(16, 6));
    f1 = register_module("f1", nn::Conv2d(nn::Conv2dOptions(6, 16, 3).padding(1)));
    f2 = register_module("f2", nn::Conv2d(nn::Conv2dOptions(16, 4, 3).padding(1)));
  }
  nn::Conv2d d1{nullptr}, d2{nullptr}, p1{nullptr}, p2{nullptr}, f1{nullptr}, f2{nullptr};
  nn::Linear pl{nullptr};
};
TORCH_MODULE(TinyNet);

class TinyModel : public Model {
 public:
  explicit TinyModel(const ModelOptions& o) : o_(o) {}
  torch::nn::Module& module() override { return *net_; }
  std::string name() const override { return "tiny"; }

  std::vector<losses::Estimate> Forward(const Batch& batch) override {
    const auto& c = batch.clip;
    const int64_t B = c.images.size(0), N = c.images.size(1), H = c.images.size(3), W = c.images.size(4);
    const int64_t E = c.ii.numel();
    const at::Tensor x = c.images / 255.0 - 0.5;
    // Starts near 0.13 and can reach the small disparities of a unit-baseline scene (floor 0.002).
    // Under autocast the convolutions return bf16: the geometry below runs in the images' dtype (fp32).
    const auto gdt = x.scalar_type();
    at::Tensor disps =
        0.002 + torch::softplus(net_->d2(torch::relu(net_->d1(x.view({B * N, 3, H, W})))).to(gdt) - 2.0);
    disps = disps.view({B, N, H, W});
    at::Tensor xi;
    if (N > 2) {
      at::Tensor ref = x.slice(1, 0, 1).expand({B, N - 2, 3, H, W});
      at::Tensor in = torch::cat({ref, x.slice(1, 2, N)}, 2).reshape({B * (N - 2), 6, H, W});
      at::Tensor h = torch::relu(net_->p2(torch::relu(net_->p1(in)))).mean({2, 3});
      xi = 0.01 * net_->pl(h).view({B, N - 2, 6}).to(gdt);
    }
    at::Tensor poses = batch.init_poses, fs;
    {
      AutocastOffGuard fp32_geometry;  // pose update and induced flow in fp32
      if (N > 2) {
        poses = torch::cat({batch.init_poses.slice(1, 0, 2),
                            geo::Retr(geo::Group::kSE3, batch.init_poses.slice(1, 2, N), xi)}, 1);
      }
      fs = std::get<0>(geo::InducedFlow(poses, disps, c.intrinsics, c.ii, c.jj));  // [B,E,H,W,2]
    }
    at::Tensor pair = torch::cat({x.index_select(1, c.ii), x.index_select(1, c.jj)}, 2).reshape({B * E, 6, H, W});
    at::Tensor out =
        net_->f2(torch::relu(net_->f1(pair))).to(gdt).view({B, E, 4, H, W}).permute({0, 1, 3, 4, 2});
    losses::Estimate e;
    e.poses = poses;
    e.disps = disps;
    e.optical_flow = o_.static_flow_only ? fs : fs + out.slice(-1, 0, 2);
    e.mask_logits = out.slice(-1, 2, 4);
    return std::vector<losses::Estimate>(size_t(o_.iters), e);
  }

 private:
  ModelOptions o_;
  TinyNet net_;
};

#ifdef D3FLOW_TRAINER_HAS_NET
net::D3FlowNetOptions NetOptions(const ModelOptions& o) {
  net::D3FlowNetOptions no;
  no.dynamic_branch = !o.static_flow_only;  // SF ablation: F_d = 0 and M_d = 1 inside the update and the DBA
  no.initial_mask_logit = o.initial_mask_logit;
  no.zero_init_dynamic_heads = o.zero_init_dynamic_heads;
  no.ba.fixedp = o.ba_fixed_frames;
  return no;
}

class D3FlowModel : public Model {
 public:
  explicit D3FlowModel(const ModelOptions& o) : o_(o), net_(NetOptions(o)) {}
  torch::nn::Module& module() override { return *net_; }
  std::string name() const override { return "d3flow"; }

  std::vector<losses::Estimate> Forward(const Batch& batch) override {
    const auto& c = batch.clip;
    const int64_t B = c.images.size(0), N = c.images.size(1), H = c.images.size(3), W = c.images.size(4);
    if (H % 8 || W % 8) throw InvalidArgument("D3FlowNet needs image sizes that are multiples of 8");
    // Depth initialised to 1 (paper appendix); intrinsics at 1/8 resolution (DROID divides by 8).
    at::Tensor disps = torch::ones({B, N, H / 8, W / 8}, c.images.options());
    std::vector<net::IterationOutput> outs =
        net_->forward(c.images, batch.init_poses, disps, c.intrinsics / 8.0, c.ii, c.jj, o_.iters);
    std::vector<losses::Estimate> est;
    for (auto& it : outs) {
      losses::Estimate e;
      e.poses = it.poses;
      e.disps = it.disps_up;
      e.optical_flow = o_.static_flow_only ? it.static_flow_up : it.optical_flow_up;
      e.mask_logits = it.mask_logits_up;
      if (!o_.static_flow_only && o_.art_from_dynamic_flow) e.dynamic_flow = it.dynamic_flow_up;
      if (it.target.defined()) {
        const at::Tensor grid = geo::CoordsGrid(it.target.size(2), it.target.size(3), it.target.options());
        e.target_flow8 = it.target - grid;  // attached: L_target (w_target) trains the update through it
      }
      if (it.static_flow.defined()) e.static_flow8 = it.static_flow.detach();
      est.push_back(std::move(e));
    }
    return est;
  }

 private:
  ModelOptions o_;
  net::D3FlowNet net_;
};
#endif

}  // namespace

std::unique_ptr<Model> MakeModel(const ModelOptions& options) {
  options.Validate();
  if (options.kind == "tiny") return std::make_unique<TinyModel>(options);
#ifdef D3FLOW_TRAINER_HAS_NET
  return std::make_unique<D3FlowModel>(options);
#else
  throw InvalidArgument("ModelOptions::kind = d3flow: this build has no d3flow_net (configure with "
                        "D3FLOW_CORE_PARTS including net), use --model tiny");
#endif
}

}  // namespace train
}  // namespace d3flow
