// The TVR-DART objective of tvr_dart_solver.h,
//   F(u) = s sum_r w_r ((A x)_r - tau_r)^2 + lambda HuberTV(S(u)),
//   x = mu_min + dmu S(u),  S(u) = g_0 + sum_j gap_j sigmoid(2 K / gap_j (u - t_j)),
// for u and the sorted gray levels g in units of dmu relative to mu_min
// (float32 [N] and [m]), gap_j = max(g_{j+1} - g_j, 1e-3), t_j the midpoints,
// lambda the TV weight with the grid-axes factor already applied.
//
// Two evaluations of the same F:
//   - tvr_dart_objective: autograd expressions, differentiable in u and g
//     (the joint gray-level stage, and the reference for the test);
//   - tvr_dart_value_and_gradient: F and dF/du in closed form, one forward and
//     one back projection and per-voxel loops,
//       dF/du_i = S'(u_i) (2 s dmu (A^T (w e))_i + lambda dHuberTV/dS_i),
//     with no autograd graph (the stage with fixed gray levels; CPU tensors).
// Tests: test_tvr_dart_solver.cpp (one against the other).
#pragma once

#include <ATen/Tensor.h>

#include "recon/solvers/baseline_support.h"

namespace dxct::recon {

struct TvrDartTerms {
  double sharpness = 4.0;       // K
  double tv_weight = 0.0;       // lambda (grid-axes factor included)
  double huber_epsilon = 1e-4;  // units of dmu
};

// S(u) for the sorted normalized gray levels g [m] (differentiable in both).
at::Tensor soft_segmentation(const at::Tensor& u, const at::Tensor& gray_levels, double sharpness);

// F(u, g) as an autograd scalar.
at::Tensor tvr_dart_objective(const baselines::DataTerm& d, const at::Tensor& u,
                              const at::Tensor& gray_levels, const TvrDartTerms& terms);

// F(u) for fixed g; writes dF/du into gradient (float32, u's shape,
// contiguous). CPU tensors only.
double tvr_dart_value_and_gradient(const baselines::DataTerm& d, const at::Tensor& u,
                                   const at::Tensor& gray_levels, const TvrDartTerms& terms,
                                   at::Tensor& gradient);

}  // namespace dxct::recon
