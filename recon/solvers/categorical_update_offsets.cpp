// The fused update with per-voxel offsets (categorical_update_kernel.h says
// why this is its own file).
#include "recon/solvers/categorical_update_kernel.h"

namespace dxct::recon::detail {

void fused_update_with_offsets(const FusedUpdate& u, const StepSizes& z) {
  switch (u.optimizer.kind) {
    case OptimizerKind::adam:
      return update_all_m<OptimizerKind::adam, true>(u, z);
    case OptimizerKind::momentum:
      return update_all_m<OptimizerKind::momentum, true>(u, z);
    case OptimizerKind::sgd:
      return update_all_m<OptimizerKind::sgd, true>(u, z);
  }
}

}  // namespace dxct::recon::detail
