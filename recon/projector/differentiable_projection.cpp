#include "recon/projector/differentiable_projection.h"

#include <torch/autograd.h>

namespace dxct::recon {

namespace {

class ProjectFunction : public torch::autograd::Function<ProjectFunction> {
 public:
  static at::Tensor forward(torch::autograd::AutogradContext* ctx, const at::Tensor& x,
                            int64_t projector_address) {
    ctx->saved_data["projector"] = projector_address;
    ctx->saved_data["shape"] = x.sizes().vec();
    const auto* p = reinterpret_cast<const Projector*>(projector_address);
    return p->forward(x.detach());
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_out) {
    const auto* p = reinterpret_cast<const Projector*>(ctx->saved_data["projector"].toInt());
    const auto shape = ctx->saved_data["shape"].toIntVector();
    const at::Tensor g = p->back(grad_out[0].contiguous()).reshape(shape);
    return {g, at::Tensor()};
  }
};

}  // namespace

at::Tensor differentiable_forward(const Projector& projector, const at::Tensor& x) {
  return ProjectFunction::apply(x, reinterpret_cast<int64_t>(&projector));
}

}  // namespace dxct::recon
