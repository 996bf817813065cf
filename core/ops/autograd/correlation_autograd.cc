// Autograd kernels of d3flow::corr_index and d3flow::alt_corr (gradients to the volume / feature maps; the
// coordinates get none, see correlation.h), registered for the Autograd dispatch key as torchvision does.
#include <torch/autograd.h>
#include <torch/library.h>
#include <torch/torch.h>

namespace d3flow {
namespace ops {
namespace {

at::Tensor CallCorrIndex(const at::Tensor& volume, const at::Tensor& coords, int64_t radius) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("d3flow::corr_index", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&, int64_t)>();
  return op.call(volume, coords, radius);
}
at::Tensor CallCorrIndexBackward(const at::Tensor& grad, const at::Tensor& coords, int64_t radius, int64_t h2,
                                 int64_t w2) {
  static auto op =
      c10::Dispatcher::singleton()
          .findSchemaOrThrow("d3flow::corr_index_backward", "")
          .typed<at::Tensor(const at::Tensor&, const at::Tensor&, int64_t, int64_t, int64_t)>();
  return op.call(grad, coords, radius, h2, w2);
}
at::Tensor CallAltCorr(const at::Tensor& f1, const at::Tensor& f2, const at::Tensor& coords, int64_t radius) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("d3flow::alt_corr", "")
                       .typed<at::Tensor(const at::Tensor&, const at::Tensor&, const at::Tensor&, int64_t)>();
  return op.call(f1, f2, coords, radius);
}
std::tuple<at::Tensor, at::Tensor> CallAltCorrBackward(const at::Tensor& grad, const at::Tensor& f1,
                                                       const at::Tensor& f2, const at::Tensor& coords,
                                                       int64_t radius) {
  static auto op = c10::Dispatcher::singleton()
                       .findSchemaOrThrow("d3flow::alt_corr_backward", "")
                       .typed<std::tuple<at::Tensor, at::Tensor>(const at::Tensor&, const at::Tensor&,
                                                                 const at::Tensor&, const at::Tensor&, int64_t)>();
  return op.call(grad, f1, f2, coords, radius);
}

class CorrIndexFunction : public torch::autograd::Function<CorrIndexFunction> {
 public:
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const at::Tensor& volume,
                                                const at::Tensor& coords, int64_t radius) {
    at::AutoDispatchBelowADInplaceOrView guard;
    ctx->saved_data["radius"] = radius;
    ctx->saved_data["h2"] = volume.size(3);
    ctx->saved_data["w2"] = volume.size(4);
    ctx->save_for_backward({coords});
    return {CallCorrIndex(volume, coords, radius)};
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 const torch::autograd::variable_list& grad_out) {
    const auto saved = ctx->get_saved_variables();
    auto gvol = CallCorrIndexBackward(grad_out[0], saved[0], ctx->saved_data["radius"].toInt(),
                                      ctx->saved_data["h2"].toInt(), ctx->saved_data["w2"].toInt());
    return {gvol, at::Tensor(), at::Tensor()};
  }
};

class AltCorrFunction : public torch::autograd::Function<AltCorrFunction> {
 public:
  static torch::autograd::variable_list forward(torch::autograd::AutogradContext* ctx, const at::Tensor& fmap1,
                                                const at::Tensor& fmap2, const at::Tensor& coords,
                                                int64_t radius) {
    at::AutoDispatchBelowADInplaceOrView guard;
    ctx->saved_data["radius"] = radius;
    ctx->save_for_backward({fmap1, fmap2, coords});
    return {CallAltCorr(fmap1, fmap2, coords, radius)};
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 const torch::autograd::variable_list& grad_out) {
    const auto s = ctx->get_saved_variables();
    auto grads = CallAltCorrBackward(grad_out[0], s[0], s[1], s[2], ctx->saved_data["radius"].toInt());
    return {std::get<0>(grads), std::get<1>(grads), at::Tensor(), at::Tensor()};
  }
};

at::Tensor CorrIndexAutograd(const at::Tensor& volume, const at::Tensor& coords, int64_t radius) {
  return CorrIndexFunction::apply(volume, coords, radius)[0];
}
at::Tensor AltCorrAutograd(const at::Tensor& fmap1, const at::Tensor& fmap2, const at::Tensor& coords,
                           int64_t radius) {
  return AltCorrFunction::apply(fmap1, fmap2, coords, radius)[0];
}

}  // namespace

TORCH_LIBRARY_IMPL(d3flow, Autograd, m) {
  m.impl("corr_index", TORCH_FN(CorrIndexAutograd));
  m.impl("alt_corr", TORCH_FN(AltCorrAutograd));
}

}  // namespace ops
}  // namespace d3flow
