#include "recon/projector/differentiable_projection.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/autograd.h>

#include "recon/projector/cpu_ray_projector.h"

namespace dxct::recon {
namespace {

TEST(DifferentiableProjection, BackwardIsTheBackProjection) {
  CircularGeometry c;
  c.type = GeometryType::fan2d;
  c.cols = 17;
  c.source_origin_mm = 40;
  c.origin_detector_mm = 20;
  c.angles_rad = {0.1, 0.9, 2.0, 3.3};
  VolumeGeometry v;
  v.ny = 9;
  v.nx = 11;
  CpuRayProjector a(expand(c), v);
  at::manual_seed(2);
  at::Tensor x = at::rand({9, 11}, at::kDouble).set_requires_grad(true);
  const at::Tensor y = at::rand({4, 1, 17}, at::kDouble);
  const at::Tensor loss = (differentiable_forward(a, x) * y).sum();
  loss.backward();
  EXPECT_LT((x.grad() - a.back(y).reshape({9, 11})).abs().max().item<double>(), 1e-12);
  EXPECT_NEAR(loss.item<double>(), (a.forward(x.detach()) * y).sum().item<double>(), 1e-12);
}

}  // namespace
}  // namespace dxct::recon
