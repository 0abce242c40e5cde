// Hard cases: nearly equal attenuations, very few views, a 60 degree arc,
// all-air data, masked pixels, very long rays in float32, TV weights from 0
// to 10x the default, and an ambiguous scene. Nothing may produce NaN or
// inf, and an ambiguous or unconverged result must say so (confidence).
#include <cmath>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/projector/cpu_ray_projector.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/fbp_solver.h"
#include "recon/solvers/sirt_solver.h"

namespace dxct::recon {
namespace {

struct Scene {
  std::unique_ptr<Projector> projector;
  Problem problem;
  at::Tensor truth;
};

Scene scene(std::vector<double> angles, std::vector<double> mu, int64_t n = 24) {
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 3 * n / 2;
  c.angles_rad = std::move(angles);
  VolumeGeometry v;
  v.ny = v.nx = n;
  Scene s;
  s.projector = std::make_unique<CpuMatrixProjector>(expand(c), v);
  s.truth = at::zeros({n * n}, at::kLong);
  auto t = s.truth.accessor<int64_t, 1>();
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double x = j - (n - 1) / 2.0, y = (n - 1) / 2.0 - i;
      if (x * x + y * y < 0.16 * n * n) t[i * n + j] = 1;
      if (std::abs(x - 2) < 0.1 * n && std::abs(y) < 0.15 * n) t[i * n + j] = 2;
    }
  std::vector<float> mf(mu.begin(), mu.end());
  s.problem.projector = s.projector.get();
  s.problem.tau = s.projector->forward(at::tensor(mf).index_select(0, s.truth)).reshape({-1});
  s.problem.weights = at::ones_like(s.problem.tau);
  s.problem.mu_per_mm = mu;
  return s;
}

std::vector<double> arc(int n, double degrees) {
  std::vector<double> a;
  for (int k = 0; k < n; ++k) a.push_back(degrees * M_PI / 180.0 * k / n);
  return a;
}

double accuracy(const at::Tensor& labels, const at::Tensor& truth) {
  return (labels.reshape({-1}).to(at::kLong) == truth).to(at::kDouble).mean().item<double>();
}

CategoricalResult run(const Problem& p, int iterations = 800, double tv = -1) {
  CategoricalOptions o;
  o.iterations = iterations;
  if (tv >= 0) o.tv_weight = tv;
  return CategoricalSolver(p, o).run();
}

void expect_sane(const CategoricalResult& r) {
  EXPECT_TRUE(r.finite);
  EXPECT_TRUE(at::isfinite(r.theta).all().item<bool>());
  EXPECT_LT((r.theta.sum(1) - 1).abs().max().item<double>(), 1e-5);
  for (double l : r.loss_history) ASSERT_TRUE(std::isfinite(l));
}

TEST(Stability, MaterialsOnePercentApart) {
  Scene s = scene(arc(30, 180), {0.0, 0.0200, 0.0202});
  const auto r = run(s.problem, 1500);
  expect_sane(r);
  // Air against the rest is easy; the two 1%-apart materials must still
  // mostly separate on noise-free data.
  EXPECT_GT(accuracy(r.labels, s.truth), 0.9);
}

TEST(Stability, FiveViews) {
  Scene s = scene(arc(5, 180), {0.0, 0.02, 0.04});
  const auto r = run(s.problem);
  expect_sane(r);
  EXPECT_GT(accuracy(r.labels, s.truth), 0.8);
}

TEST(Stability, SixtyDegreeArc) {
  Scene s = scene(arc(30, 60), {0.0, 0.02, 0.04});
  const auto r = run(s.problem);
  expect_sane(r);
  const auto sirt = SirtSolver(s.problem, {}).run();
  EXPECT_GE(accuracy(r.labels, s.truth), accuracy(sirt.labels, s.truth));
}

TEST(Stability, AllAirDataAndMaskedPixels) {
  Scene s = scene(arc(12, 180), {0.0, 0.02, 0.04});
  s.problem.tau.zero_();
  s.problem.tau.slice(0, 0, 40).fill_(NAN);
  s.problem.weights.slice(0, 0, 40).fill_(0.0);
  const auto r = run(s.problem, 200);
  expect_sane(r);
  EXPECT_EQ(r.labels.to(at::kLong).sum().item<int64_t>(), 0);
  EXPECT_TRUE(at::isfinite(SirtSolver(s.problem, {}).run().mu).all().item<bool>());
  EXPECT_TRUE(at::isfinite(reconstruct_fbp(s.problem).mu).all().item<bool>());
}

TEST(Stability, TvWeightFromZeroToTenTimesTheDefault) {
  Scene s = scene(arc(10, 180), {0.0, 0.02, 0.04});
  const double def = CategoricalOptions{}.tv_weight;
  for (double tv : {0.0, def, 3 * def, 10 * def}) {
    const auto r = run(s.problem, 300, tv);
    expect_sane(r);
  }
}

TEST(Stability, LongRaysAccumulateInDouble) {
  // The 512^3 diagonal: one ray through a 512^3 grid of 0.1 mm voxels along
  // (1, 1, 1) crosses ~1500 voxels; in float32 with double accumulation its
  // optical depth matches the exact 512 sqrt(3) * 0.1 * mu.
  ProjectionGeometry g;
  g.type = GeometryType::parallel3d;
  g.rows = g.cols = 1;
  const double r3 = 1.0 / std::sqrt(3.0);
  g.vectors.push_back({r3, r3, r3, 0, 0, 0, r3, -r3, 0, r3 * 0.5, r3 * 0.5, -r3});
  VolumeGeometry v;
  v.nz = v.ny = v.nx = 512;
  v.vx_mm = v.vy_mm = v.vz_mm = 0.1;
  CpuRayProjector a(g, v);
  const at::Tensor x = at::full({512, 512, 512}, 0.0137f);
  const double tau = a.forward(x).item<double>();
  EXPECT_NEAR(tau, 512 * std::sqrt(3.0) * 0.1 * 0.0137, 1e-5 * tau);
}

TEST(Stability, AmbiguousSceneStaysMixedAndSaysSo) {
  // One view straight down: any arrangement within a column with the same
  // column sum fits equally. The result must be finite and report low
  // confidence instead of claiming a converged segmentation.
  Scene s = scene({0.0}, {0.0, 0.02, 0.04}, 16);
  const auto r = run(s.problem, 400, 0.0);
  expect_sane(r);
  EXPECT_LT(r.confident_fraction, 0.99);
}

}  // namespace
}  // namespace dxct::recon
