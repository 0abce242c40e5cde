#include "recon/solvers/total_variation.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/autograd.h>

namespace dxct::recon {
namespace {

// Reference TV with libtorch autograd: forward differences, zero at faces.
at::Tensor reference_tv(const at::Tensor& theta, const VolumeGeometry& v, double eps) {
  const int64_t m = theta.size(1);
  const at::Tensor t = theta.reshape({v.nz, v.ny, v.nx, m});
  at::Tensor sq = at::full({v.nz, v.ny, v.nx}, eps * eps, theta.options());
  auto add = [&](int dim) {
    if (t.size(dim) < 2) return;
    const at::Tensor d = t.narrow(dim, 1, t.size(dim) - 1) - t.narrow(dim, 0, t.size(dim) - 1);
    at::Tensor full = at::zeros_like(t);
    full.narrow(dim, 0, t.size(dim) - 1).copy_(d);
    sq = sq + (full * full).sum(3);
  };
  add(2);  // x
  add(1);  // y
  add(0);  // z
  return (sq.sqrt() - eps).sum();
}

void check(const VolumeGeometry& v) {
  at::manual_seed(7);
  at::Tensor theta = at::rand({v.voxel_count(), 3}, at::kDouble);
  const double eps = 1e-3;
  at::Tensor leaf = theta.clone().set_requires_grad(true);
  at::Tensor ref = reference_tv(leaf, v, eps);
  ref.backward();
  at::Tensor grad = at::zeros_like(theta);
  const double tv = total_variation_add_gradient(theta, v, eps, 2.5, grad);
  EXPECT_NEAR(tv, ref.item<double>(), 1e-9 * std::abs(tv));
  EXPECT_LT((grad - 2.5 * leaf.grad()).abs().max().item<double>(), 1e-10);
}

TEST(TotalVariation, MatchesAutograd2d) {
  VolumeGeometry v;
  v.ny = 7;
  v.nx = 9;
  check(v);
}

TEST(TotalVariation, MatchesAutograd3d) {
  VolumeGeometry v;
  v.nz = 4;
  v.ny = 5;
  v.nx = 6;
  check(v);
}

TEST(TotalVariation, ConstantFieldHasNoVariation) {
  VolumeGeometry v;
  v.ny = 5;
  v.nx = 5;
  at::Tensor theta = at::full({25, 2}, 0.5, at::kFloat);
  at::Tensor g = at::zeros_like(theta);
  EXPECT_NEAR(total_variation_add_gradient(theta, v, 1e-3, 1.0, g), 0.0, 1e-6);
  EXPECT_EQ(g.abs().max().item<float>(), 0.0f);
}

}  // namespace
}  // namespace dxct::recon
