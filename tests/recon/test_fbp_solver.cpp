#include "recon/solvers/fbp_solver.h"

#include <cmath>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_ray_projector.h"

namespace dxct::recon {
namespace {

constexpr int64_t n = 64;

// nz slices of n x n voxels of 1 mm, a disc of radius 20 mm and mu 0.02 / mm.
at::Tensor disc(int64_t nz) {
  at::Tensor x = at::zeros({nz, n, n});
  auto acc = x.accessor<float, 3>();
  for (int64_t s = 0; s < nz; ++s)
    for (int64_t i = 0; i < n; ++i)
      for (int64_t j = 0; j < n; ++j) {
        const double xx = j - (n - 1) / 2.0, yy = (n - 1) / 2.0 - i;
        if (xx * xx + yy * yy < 20.0 * 20.0) acc[s][i][j] = 0.02f;
      }
  return x;
}

// A uniform disc of mu = 0.02 / mm: FBP recovers its value in the interior.
void check(GeometryType type, int64_t nz) {
  VolumeGeometry v;
  v.nz = nz;
  v.ny = v.nx = n;
  CircularGeometry c;
  c.type = type;
  c.cols = 96;
  c.rows = nz > 1 ? 24 : 1;
  c.spacing_u_mm = c.spacing_v_mm = 1.0;
  c.source_origin_mm = 300;
  c.origin_detector_mm = 100;
  for (int k = 0; k < 180; ++k) c.angles_rad.push_back(2 * M_PI * k / 180);
  const auto g = expand(c);
  const at::Tensor x = disc(nz);
  CpuRayProjector a(g, v);
  Problem p{&a, a.forward(x).reshape({-1}), {}, {0.0, 0.02}, at::Tensor()};
  p.weights = at::ones_like(p.tau);
  const FbpResult r = reconstruct_fbp(p);
  const double centre = r.mu[nz / 2].slice(0, 24, 40).slice(1, 24, 40).mean().item<double>();
  EXPECT_NEAR(centre, 0.02, 0.001) << to_string(type);
  const double outside = r.mu[nz / 2][2][2].item<double>();
  EXPECT_NEAR(outside, 0.0, 0.002);
  const double acc_labels =
      (r.labels.to(at::kLong) == (x > 0.01).to(at::kLong)).to(at::kDouble).mean().item<double>();
  EXPECT_GT(acc_labels, 0.98) << to_string(type);
}

TEST(Fbp, ParallelBeamRecoversADisc) { check(GeometryType::parallel2d, 1); }
TEST(Fbp, FanBeamRecoversADisc) { check(GeometryType::fan2d, 1); }
TEST(Fbp, ConeBeamFdkRecoversACylinder) { check(GeometryType::cone3d, 8); }

// A dead detector column in the disc's shadow (weight 0, NaN data): FBP
// fills it in from its neighbours instead of taking it for a zero, which
// would draw a ring through the disc.
TEST(Fbp, ADeadDetectorColumnDrawsNoRing) {
  VolumeGeometry v;
  v.ny = v.nx = n;
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 96;
  c.spacing_u_mm = 1.0;
  for (int k = 0; k < 180; ++k) c.angles_rad.push_back(M_PI * k / 180);
  const auto g = expand(c);
  const at::Tensor x = disc(1);
  CpuRayProjector a(g, v);
  Problem clean{&a, a.forward(x).reshape({-1}), {}, {0.0, 0.02}, at::Tensor()};
  clean.weights = at::ones_like(clean.tau);
  Problem dead = clean;
  dead.tau = clean.tau.clone().reshape({180, 96});
  dead.weights = clean.weights.clone().reshape({180, 96});
  dead.tau.select(1, 40).fill_(NAN);
  dead.weights.select(1, 40).fill_(0.0f);
  const at::Tensor reference = reconstruct_fbp(clean).mu, with_dead = reconstruct_fbp(dead).mu;
  ASSERT_TRUE(at::isfinite(with_dead).all().item<bool>());
  EXPECT_LT((with_dead - reference).abs().max().item<double>(), 0.002);
  EXPECT_EQ(reconstruct_fbp(dead).labels.ne(reconstruct_fbp(clean).labels).sum().item<int64_t>(), 0);
}

}  // namespace
}  // namespace dxct::recon
