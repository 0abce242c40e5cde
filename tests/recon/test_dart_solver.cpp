#include "recon/solvers/dart_solver.h"

#include <cmath>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/solvers/sirt_solver.h"

namespace dxct::recon {
namespace {

TEST(Dart, KeepsUpWithSirtAndFixesInteriorVoxels) {
  const int64_t n = 32;
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 48;
  for (int k = 0; k < 5; ++k) c.angles_rad.push_back(M_PI * k / 5);
  VolumeGeometry v;
  v.ny = v.nx = n;
  CpuMatrixProjector a(expand(c), v);
  at::Tensor truth = at::zeros({n * n}, at::kLong);
  auto t = truth.accessor<int64_t, 1>();
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double x = j - 15.5, y = 15.5 - i;
      if (x * x + y * y < 150) t[i * n + j] = 2;
      if (std::abs(x) < 4 && std::abs(y - 2) < 3) t[i * n + j] = 1;
      if ((x - 6) * (x - 6) + (y + 6) * (y + 6) < 6) t[i * n + j] = 0;
    }
  const at::Tensor mu = at::tensor(std::vector<float>{0.0f, 0.02f, 0.04f});
  Problem p{&a, a.forward(mu.index_select(0, truth)).reshape({-1}), {}, {0.0, 0.02, 0.04}, at::Tensor()};
  p.weights = at::ones_like(p.tau);
  auto acc = [&](const at::Tensor& l) {
    return (l.reshape({-1}).to(at::kLong) == truth).to(at::kDouble).mean().item<double>();
  };
  const double sirt = acc(SirtSolver(p, {}).run().labels);
  DartOptions o;
  o.dart_iterations = 30;
  const auto r = reconstruct_dart(p, o);
  EXPECT_EQ(r.iterations, 30);
  EXPECT_TRUE(at::isfinite(r.mu).all().item<bool>());
  // On a scene this small SIRT is already near its best; DART must not lose
  // more than a point (on the 128^2 benchmark phantoms it gains 1-4 points).
  EXPECT_GT(acc(r.labels), sirt - 0.01);
  // Most voxels end exactly on a material value (fixed at the segmentation).
  const at::Tensor on_material = (r.mu.reshape({-1, 1}) == mu.reshape({1, 3})).any(1);
  EXPECT_GT(on_material.to(at::kDouble).mean().item<double>(), 0.5);
  DartOptions bad;
  bad.free_probability = 2;
  EXPECT_THROW(reconstruct_dart(p, bad), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
