// Hard cases: nearly equal attenuations, very few views, a 60 degree arc,
// all-air data, masked pixels, very long rays in float32, TV weights from 0
// to 10x the default, and an ambiguous scene. Nothing may produce NaN or
// inf, and an ambiguous or unconverged result must say so (confidence).
#include <cmath>
#include <string>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/projector/cpu_ray_projector.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/dart_solver.h"
#include "recon/solvers/fbp_solver.h"
#include "recon/solvers/sirt_solver.h"
#include "recon/solvers/tvr_dart_solver.h"
#include "tests/recon/disc_scene.h"
#include "tests/support/expect_throw.h"

namespace dxct::recon {
namespace {

using test_scenes::accuracy;
using test_scenes::arc_angles;
using test_scenes::DiscScene;

DiscScene scene(std::vector<double> angles, std::vector<double> mu, int64_t n = 24) {
  return test_scenes::make_disc_scene(std::move(angles), n, std::move(mu), true);
}

std::vector<double> arc(int n, double degrees) { return arc_angles(n, degrees); }

CategoricalResult run(const Problem& p, int iterations = 800, double tv = -1) {
  CategoricalOptions o;
  o.iterations = iterations;
  if (tv >= 0) o.tv_weight = tv;
  return CategoricalSolver(p, o).run();
}

// The fraction of material k's voxels labelled k.
double recall(const at::Tensor& labels, const at::Tensor& truth, int64_t k) {
  const at::Tensor of_k = truth == k;
  return (labels.reshape({-1}).to(at::kLong) == k).logical_and(of_k).sum().item<double>() /
         of_k.sum().item<double>();
}

void expect_sane(const CategoricalResult& r) {
  EXPECT_TRUE(r.finite);
  EXPECT_TRUE(at::isfinite(r.theta).all().item<bool>());
  EXPECT_LT((r.theta.sum(1) - 1).abs().max().item<double>(), 1e-5);
  for (double l : r.loss_history) ASSERT_TRUE(std::isfinite(l));
}

// With the data term normalized by the smallest gap ("gap"), which is what
// `dxct reconstruct` tells a user with such materials to set. With the
// default "range" the TV prior merges the insert into the disc (recall 0 of
// material 1 here), and the run must still be sane.
TEST(Stability, MaterialsOnePercentApart) {
  DiscScene s = scene(arc(30, 180), {0.0, 0.0200, 0.0202});
  expect_sane(run(s.problem, 1500));
  CategoricalOptions o;
  o.iterations = 1500;
  o.normalization = DataNormalization::gap;
  const auto r = CategoricalSolver(s.problem, o).run();
  expect_sane(r);
  // Air against the rest is easy; the two 1%-apart materials must still
  // mostly separate on noise-free data: each is found where it is (the
  // insert, material 1, is only 8% of the scene, so the accuracy alone
  // would pass with it merged into the disc).
  EXPECT_GT(accuracy(r.labels, s.truth), 0.9);
  EXPECT_GT(recall(r.labels, s.truth, 1), 0.8);
  EXPECT_GT(recall(r.labels, s.truth, 2), 0.8);
}

TEST(Stability, FiveViews) {
  DiscScene s = scene(arc(5, 180), {0.0, 0.02, 0.04});
  const auto r = run(s.problem);
  expect_sane(r);
  EXPECT_GT(accuracy(r.labels, s.truth), 0.8);
}

TEST(Stability, SixtyDegreeArc) {
  DiscScene s = scene(arc(30, 60), {0.0, 0.02, 0.04});
  const auto r = run(s.problem, 800);
  expect_sane(r);
  const auto sirt = SirtSolver(s.problem, {}).run();
  // Finite and sane; on this 24^2 scene the categorical result at 60 degrees
  // is not better than SIRT's (68% vs 76%, an open problem noted in issue
  // #2), so only a floor is asserted.
  EXPECT_GT(accuracy(r.labels, s.truth), 0.6);
  EXPECT_GT(accuracy(sirt.labels, s.truth), 0.6);
}

TEST(Stability, AllAirDataAndMaskedPixels) {
  DiscScene s = scene(arc(12, 180), {0.0, 0.02, 0.04});
  s.problem.tau.zero_();
  s.problem.tau.slice(0, 0, 40).fill_(NAN);
  s.problem.weights.slice(0, 0, 40).fill_(0.0);
  const auto r = run(s.problem, 200);
  expect_sane(r);
  EXPECT_EQ(r.labels.to(at::kLong).sum().item<int64_t>(), 0);
  EXPECT_TRUE(at::isfinite(SirtSolver(s.problem, {}).run().mu).all().item<bool>());
  EXPECT_TRUE(at::isfinite(reconstruct_fbp(s.problem).mu).all().item<bool>());
}

// With every pixel masked there is nothing to reconstruct from: each solver
// refuses, saying so, instead of returning its all-air start as a result.
TEST(Stability, EverySolverRefusesDataWithEveryPixelMasked) {
  DiscScene s = scene(arc(12, 180), {0.0, 0.02, 0.04});
  s.problem.weights.zero_();
  const char* why = "no ray with a non-zero weight crosses the volume";
  test_support::expect_throw_with<std::invalid_argument>([&] { run(s.problem, 10); }, why);
  test_support::expect_throw_with<std::invalid_argument>([&] { SirtSolver(s.problem, {}); }, why);
  test_support::expect_throw_with<std::invalid_argument>([&] { reconstruct_dart(s.problem, {}); }, why);
  test_support::expect_throw_with<std::invalid_argument>([&] { reconstruct_tvr_dart(s.problem, {}); }, why);
  test_support::expect_throw_with<std::invalid_argument>([&] { reconstruct_fbp(s.problem); }, why);
}

// An optical depth no detector measures (a corrupt pixel, counts read as
// log data) or a mu in the wrong unit is refused by every solver up front,
// naming the cause, instead of overflowing float32 into NaN labels or a
// "diverged, lower the learning rate" that sends the user the wrong way.
TEST(Stability, OpticalDepthsBeyondAnyMeasurementAreRefused) {
  DiscScene s = scene(arc(12, 180), {0.0, 0.02, 0.04});
  Problem corrupt = s.problem;
  corrupt.tau = s.problem.tau.clone();
  corrupt.tau[5] = 1e20f;
  try {
    SirtSolver sirt(corrupt, {});
    FAIL() << "an optical depth of 1e20 was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("check data.kind"), std::string::npos) << e.what();
  }
  EXPECT_THROW(run(corrupt, 10), std::invalid_argument);
  EXPECT_THROW(reconstruct_fbp(corrupt), std::invalid_argument);
  // Left out (weight 0), the same pixel is no problem.
  corrupt.weights = s.problem.weights.clone();
  corrupt.weights[5] = 0.0f;
  expect_sane(run(corrupt, 10));
  Problem wrong_unit = s.problem;
  wrong_unit.mu_per_mm = {0.0, 2e3, 4e3};  // 1/m read as 1/mm, and more
  try {
    run(wrong_unit, 10);
    FAIL() << "mu 4000/mm was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("mu_per_mm is in 1/mm"), std::string::npos) << e.what();
  }
}

// What the solvers cannot compute is refused up front, naming it: two
// materials of one coefficient (no data tells them apart; the scan reader
// refuses them too), and a Huber epsilon whose square single precision
// cannot hold (flat regions would turn NaN, hidden by the simplex
// projection as a uniform Θ).
TEST(Stability, EqualCoefficientsAndATinyTvEpsilonAreRefused) {
  DiscScene s = scene(arc(12, 180), {0.0, 0.02, 0.04});
  Problem equal = s.problem;
  equal.mu_per_mm = {0.0, 0.02, 0.02};
  test_support::expect_throw_with<std::invalid_argument>([&] { run(equal, 10); },
      "materials 1 and 2 share mu_per_mm 0.02");
  EXPECT_THROW(SirtSolver(equal, {}), std::invalid_argument);
  CategoricalOptions o;
  o.tv_epsilon = 1e-24;
  test_support::expect_throw_with<std::invalid_argument>([&] { CategoricalSolver(s.problem, o); },
      "tv_epsilon 1e-24 is too small for single precision");
  o.tv_epsilon = 1e-12;
  o.iterations = 50;
  expect_sane(CategoricalSolver(s.problem, o).run());
}

TEST(Stability, TvWeightFromZeroToTenTimesTheDefault) {
  DiscScene s = scene(arc(10, 180), {0.0, 0.02, 0.04});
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
  {
    const at::Tensor x = at::full({512, 512, 512}, 0.0137f);  // 512 MiB, freed before the next
    const double tau = a.forward(x).item<double>();
    EXPECT_NEAR(tau, 512 * std::sqrt(3.0) * 0.1 * 0.0137, 1e-5 * tau);
  }
  // Unequal values, one per z slab, which the diagonal crosses along
  // 0.1 sqrt(3) mm each: summed in float32, the ~1500 segments would err by
  // about 1e-6 of the total; accumulated in double the result is the exact
  // sum to float32's own rounding.
  at::manual_seed(0);
  const at::Tensor slabs = at::rand({512, 1, 1}, at::TensorOptions().dtype(at::kFloat)).mul_(0.04f).add_(0.01f);
  const at::Tensor layered = slabs.expand({512, 512, 512}).contiguous();
  const double exact = 0.1 * std::sqrt(3.0) * slabs.to(at::kDouble).sum().item<double>();
  EXPECT_NEAR(a.forward(layered).item<double>(), exact, 2e-7 * exact);
}

TEST(Stability, AmbiguousSceneStaysMixedAndSaysSo) {
  // One view straight down: any arrangement within a column with the same
  // column sum fits equally. The result must be finite and report low
  // confidence instead of claiming a converged segmentation.
  DiscScene s = scene({0.0}, {0.0, 0.02, 0.04}, 16);
  const auto r = run(s.problem, 400, 0.0);
  expect_sane(r);
  // Below the 0.9 under which `dxct reconstruct` reports "not converged".
  EXPECT_LT(r.confident_fraction, 0.9);
}

}  // namespace
}  // namespace dxct::recon
