// A x as a libtorch autograd operation whose backward is the back
// projection A^T, so objectives built from projections can be differentiated
// with autograd (the surrogate gradient's reference, custom losses).
// Tests: test_differentiable_projection.cpp.
#pragma once

#include <ATen/Tensor.h>

#include "recon/projector/projector.h"

namespace dxct::recon {

// Returns A x ([n_proj, rows, cols]); gradients flow to x through A^T.
// The projector must outlive the autograd graph.
at::Tensor differentiable_forward(const Projector& projector, const at::Tensor& x);

}  // namespace dxct::recon
