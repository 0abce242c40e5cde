// Isotropic total variation over the categorical field Theta (Eq. 21):
//   TV(Theta) = sum_i sqrt( sum_k sum_axes (Theta_{i+e,k} - Theta_{i,k})^2 + eps^2 ) - eps
// with forward differences inside the grid (zero across its faces); the
// gradient magnitude is taken across all material channels together.
// Theta is [N, m] with N = nz * ny * nx voxels in row-major order.
// Tests: test_total_variation.cpp (against autograd).
#pragma once

#include <ATen/Tensor.h>

#include "recon/geometry/geometry.h"

namespace dxct::recon {

// Returns TV(Theta) and adds weight * dTV/dTheta into gradient ([N, m]).
// TV(Theta) of a raw [N, m] array; writes 1 / norm per voxel, computed in
// the precision N (for tv::add_gradient_row in total_variation_kernel.h and
// the fused categorical update). Instantiated for <float, float>,
// <float, double> and <double, double>.
template <class T, class N>
double total_variation_inverse_norms(const T* theta, const VolumeGeometry& volume, int64_t m,
                                     double eps, N* inv_norm);

double total_variation_add_gradient(const at::Tensor& theta,
                                    const VolumeGeometry& volume, double eps,
                                    double weight, at::Tensor& gradient);

}  // namespace dxct::recon
