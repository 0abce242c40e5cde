#include "recon/solvers/categorical_update.h"

#include <cmath>
#include <stdexcept>

#include "recon/solvers/categorical_update_kernel.h"

namespace dxct::recon {

namespace {

using detail::StepSizes;
using detail::update_all_m;

template <OptimizerKind Kind>
void update_all(const FusedUpdate& u, const StepSizes& z) {
  update_all_m<Kind, false>(u, z);
}

}  // namespace

void fused_categorical_update(const FusedUpdate& u) {
  const OptimizerSettings& o = u.optimizer;
  const OptimizerSettings& od = u.offset_optimizer;
  if (u.delta != nullptr && od.kind != o.kind) {
    throw std::invalid_argument("the offsets' optimizer must be the same kind as Theta's");
  }
  StepSizes z{0.0, 1.0, 0.0, 1.0};
  if (o.kind == OptimizerKind::adam) {
    z.step_size = o.learning_rate / (1.0 - std::pow(o.beta1, static_cast<double>(u.step)));
    z.sqrt_bias2 = std::sqrt(1.0 - std::pow(o.beta2, static_cast<double>(u.step)));
    z.offset_step_size = od.learning_rate / (1.0 - std::pow(od.beta1, static_cast<double>(u.offset_step)));
    z.offset_sqrt_bias2 = std::sqrt(1.0 - std::pow(od.beta2, static_cast<double>(u.offset_step)));
  }
  if (u.delta != nullptr) {
    detail::fused_update_with_offsets(u, z);
    return;
  }
  switch (o.kind) {
    case OptimizerKind::adam:
      update_all<OptimizerKind::adam>(u, z);
      break;
    case OptimizerKind::momentum:
      update_all<OptimizerKind::momentum>(u, z);
      break;
    case OptimizerKind::sgd:
      update_all<OptimizerKind::sgd>(u, z);
      break;
  }
}

}  // namespace dxct::recon
