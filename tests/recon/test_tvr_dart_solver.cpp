#include "recon/solvers/tvr_dart_solver.h"

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <string>

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include "recon/projector/cpu_ray_projector.h"
#include "recon/solvers/sirt_solver.h"
#include "recon/solvers/tvr_dart_objective.h"
#include "tests/recon/disc_scene.h"
#include "tests/support/verbose.h"

namespace dxct::recon {
namespace {

using test_scenes::accuracy;
using test_scenes::DiscScene;
using test_scenes::golden_angles;
using test_scenes::make_disc_scene;

using test_support::verbose;

void expect_sane(const TvrDartResult& r) {
  EXPECT_TRUE(r.finite);
  EXPECT_TRUE(at::isfinite(r.mu).all().item<bool>());
  for (double l : r.loss_history) ASSERT_TRUE(std::isfinite(l));
  for (double g : r.gray_levels_per_mm) ASSERT_TRUE(std::isfinite(g));
}

// The closed-form objective and gradient against autograd through the same
// expressions: u spans the steps of S (both tails and the thresholds), with
// flat patches where the Huber norm is quadratic; unequal gray-level gaps,
// masked rays, and a TV weight of 0.
void expect_closed_form_matches_autograd(const ProjectionGeometry& g, const VolumeGeometry& v) {
  CpuRayProjector a(g, v);
  const std::vector<double> mu{0.0, 0.01, 0.025, 0.04};
  Problem p;
  p.projector = &a;
  p.mu_per_mm = mu;
  const int64_t n = v.voxel_count();
  at::manual_seed(3);
  const at::Tensor truth = at::randint(0, 4, {n}, at::kLong);
  p.tau = a.forward(baselines::mu_tensor(mu).index_select(0, truth)).reshape({-1});
  p.tau = p.tau + 0.002 * at::randn_like(p.tau);
  p.weights = (at::rand_like(p.tau) > 0.1).to(at::kFloat);
  const baselines::DataTerm d = baselines::make_data_term(p);
  at::Tensor u = at::rand({n}, at::kFloat) * 1.4f - 0.2f;
  // Nearly flat: |grad S| below eps (the quadratic branch of the Huber norm).
  u.slice(0, 0, n / 2).copy_(0.3f + 1e-4f * at::rand({n / 2}, at::kFloat));
  const at::Tensor gamma = at::tensor(std::vector<float>{0.0f, 0.25f, 0.625f, 1.0f});
  for (double tv_weight : {0.0, 0.05}) {
    TvrDartTerms t;
    t.sharpness = 4.0;
    t.tv_weight = tv_weight;
    t.huber_epsilon = 1e-3;
    const at::Tensor leaf = u.clone().set_requires_grad(true);
    const at::Tensor loss = tvr_dart_objective(d, leaf, gamma, t);
    loss.backward();
    at::Tensor grad = at::zeros({n}, at::kFloat);
    const double value = tvr_dart_value_and_gradient(d, u, gamma, t, grad);
    EXPECT_NEAR(value, loss.item<double>(), 1e-5 * std::abs(loss.item<double>())) << tv_weight;
    const double scale = leaf.grad().abs().max().item<double>();
    ASSERT_GT(scale, 0.0);
    EXPECT_LT((grad - leaf.grad()).abs().max().item<double>(), 1e-4 * scale) << tv_weight;
  }
}

TEST(TvrDartObjective, ClosedFormMatchesAutogradParallel2d) {
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 23;
  c.angles_rad = golden_angles(9);
  expect_closed_form_matches_autograd(expand(c), test_scenes::volume_of(1, 14, 16));
}

TEST(TvrDartObjective, ClosedFormMatchesAutogradCone3d) {
  CircularGeometry c;
  c.type = GeometryType::cone3d;
  c.cols = 13;
  c.rows = 11;
  c.source_origin_mm = 50;
  c.origin_detector_mm = 30;
  c.angles_rad = golden_angles(5);
  expect_closed_form_matches_autograd(expand(c), test_scenes::volume_of(6, 7, 8));
}

TEST(TvrDart, SegmentsTheDiscSceneAndLowersItsObjective) {
  DiscScene s = make_disc_scene(golden_angles(25), 32, {0.0, 0.02, 0.04}, true);
  TvrDartOptions o;
  o.iterations = 200;
  const TvrDartResult r = reconstruct_tvr_dart(s.problem, o);
  expect_sane(r);
  const double acc = accuracy(r.labels, s.truth);
  const double sirt = accuracy(SirtSolver(s.problem, {}).run().labels, s.truth);
  if (verbose()) std::cout << "tvr-dart " << acc << " sirt " << sirt << " it " << r.iterations << "\n";
  EXPECT_GE(acc, 0.97);
  EXPECT_GE(acc, sirt);
  ASSERT_GE(r.loss_history.size(), 2u);
  EXPECT_LT(r.loss_history.back(), r.loss_history.front());
  EXPECT_GT(r.iterations, 0);
  EXPECT_LE(r.iterations, o.iterations);
  // Known gray levels are returned unchanged.
  EXPECT_NEAR(r.gray_levels_per_mm[1], 0.02, 1e-7);
}

TEST(TvrDart, BeatsSirtOnALimitedArc) {
  // 12 views over 120 degrees: SIRT + thresholding 97.7%, TVR-DART 100%
  // (measured; K 2-8 and tv_weight 0.003-0.03 all reach 100% here).
  DiscScene s = make_disc_scene(test_scenes::arc_angles(12, 120), 32, {0.0, 0.02, 0.04}, true);
  const double sirt = accuracy(SirtSolver(s.problem, {}).run().labels, s.truth);
  TvrDartOptions o;
  o.iterations = 300;
  const TvrDartResult r = reconstruct_tvr_dart(s.problem, o);
  expect_sane(r);
  const double acc = accuracy(r.labels, s.truth);
  if (verbose()) std::cout << "120 deg tvr-dart " << acc << " sirt " << sirt << "\n";
  EXPECT_GE(acc, 0.99);
  EXPECT_GT(acc, sirt);
}

TEST(TvrDart, EstimatesTheGrayLevelsFromAPerturbedStart) {
  DiscScene s = make_disc_scene(golden_angles(25), 32, {0.0, 0.02, 0.04}, true);
  TvrDartOptions o;
  o.estimate_gray_levels = true;
  o.estimation_iterations = 200;
  o.iterations = 50;
  o.initial_gray_levels = {0.001, 0.0215, 0.037};
  const TvrDartResult r = reconstruct_tvr_dart(s.problem, o);
  expect_sane(r);
  if (verbose()) {
    std::cout << "gray levels " << r.gray_levels_per_mm[0] << " " << r.gray_levels_per_mm[1] << " "
              << r.gray_levels_per_mm[2] << " acc " << accuracy(r.labels, s.truth) << "\n";
  }
  EXPECT_NEAR(r.gray_levels_per_mm[0], 0.0, 0.0008);   // 2% of the range
  EXPECT_NEAR(r.gray_levels_per_mm[1], 0.02, 0.0006);  // 3%
  EXPECT_NEAR(r.gray_levels_per_mm[2], 0.04, 0.0012);  // 3%
  EXPECT_GE(accuracy(r.labels, s.truth), 0.95);
}

TEST(TvrDart, HardCasesStayFinite) {
  TvrDartOptions o;
  o.iterations = 100;
  o.sirt_start_iterations = 50;
  {  // Every ray masked: a clear error, not garbage.
    DiscScene s = make_disc_scene(golden_angles(8), 16, {0.0, 0.02, 0.04}, true);
    s.problem.weights.zero_();
    try {
      reconstruct_tvr_dart(s.problem, o);
      ADD_FAILURE() << "expected std::invalid_argument";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("masked"), std::string::npos) << e.what();
    }
  }
  {  // 5 views.
    DiscScene s = make_disc_scene(test_scenes::arc_angles(5, 180), 24, {0.0, 0.02, 0.04}, true);
    const TvrDartResult r = reconstruct_tvr_dart(s.problem, o);
    expect_sane(r);
    if (verbose()) std::cout << "5 views " << accuracy(r.labels, s.truth) << "\n";
    EXPECT_GT(accuracy(r.labels, s.truth), 0.7);
  }
  {  // Materials 1% apart, also with gray-level estimation.
    DiscScene s = make_disc_scene(test_scenes::arc_angles(20, 180), 24, {0.0, 0.0200, 0.0202}, true);
    const TvrDartResult r = reconstruct_tvr_dart(s.problem, o);
    expect_sane(r);
    TvrDartOptions e = o;
    e.estimate_gray_levels = true;
    e.estimation_iterations = 50;
    const TvrDartResult re = reconstruct_tvr_dart(s.problem, e);
    expect_sane(re);
    if (verbose()) {
      std::cout << "1% apart " << accuracy(r.labels, s.truth) << " est "
                << accuracy(re.labels, s.truth) << "\n";
    }
    EXPECT_GT(accuracy(r.labels, s.truth), 0.6);
  }
}

// The evaluation budget stops a stage at evaluations_per_iteration x
// iterations objective evaluations (plus at most one line search), and does
// not bind where the line search is cheap.
TEST(TvrDart, EvaluationBudgetBoundsTheWork) {
  DiscScene s = make_disc_scene(golden_angles(25), 32, {0.0, 0.02, 0.04}, true);
  TvrDartOptions o;
  o.iterations = 200;
  o.evaluations_per_iteration = 0;
  const TvrDartResult free_run = reconstruct_tvr_dart(s.problem, o);
  EXPECT_FALSE(free_run.budget_reached);
  EXPECT_GT(free_run.evaluations, 0);
  o.evaluations_per_iteration = 3;  // the default
  const TvrDartResult roomy = reconstruct_tvr_dart(s.problem, o);
  if (verbose()) std::cout << "evaluations: free " << free_run.evaluations << " budget 3: " << roomy.evaluations << "\n";
  // Here the line search is cheap (230 evaluations for 200 iterations).
  ASSERT_LT(free_run.evaluations, 3 * o.iterations);
  EXPECT_FALSE(roomy.budget_reached);
  EXPECT_EQ(roomy.evaluations, free_run.evaluations);
  EXPECT_TRUE(at::equal(roomy.labels, free_run.labels));
  o.evaluations_per_iteration = 1;
  o.iterations = 400;
  const TvrDartResult tight = reconstruct_tvr_dart(s.problem, o);
  expect_sane(tight);
  if (verbose()) std::cout << "budget 1: " << tight.evaluations << " evaluations, " << tight.iterations << " iterations\n";
  // 1 per iteration binds (400 evaluations after 354 iterations).
  EXPECT_LE(tight.evaluations, 400 + 26);
  EXPECT_TRUE(tight.budget_reached);
  EXPECT_LT(tight.iterations, o.iterations);
  o.evaluations_per_iteration = 0.5;
  EXPECT_THROW(o.validate(), std::invalid_argument);
}

// The same data give the same result, whatever the number of threads and
// the machine's load: the objective's sums over rays and voxels are split
// and joined the same way every time (a sum in another order moves the loss
// in its last bits, and L-BFGS's line search then takes other steps; the
// bench's poisson-3d TVR-DART row moved from 89.95% to 89.92% under load).
// 64^2 voxels and 60 views of 96 rays: several chunks of each sum.
TEST(TvrDart, TheResultDoesNotDependOnTheThreadCount) {
  DiscScene s = make_disc_scene(test_scenes::arc_angles(60, 120), 64, {0.0, 0.02, 0.04}, true);
  TvrDartOptions o;
  o.iterations = 150;
  const auto run_on = [&](int threads) {
    tbb::task_arena arena(threads);
    TvrDartResult r;
    arena.execute([&] { r = reconstruct_tvr_dart(s.problem, o); });
    return r;
  };
  const TvrDartResult one = run_on(1);
  for (int threads : {2, 3, 4}) {
    const TvrDartResult many = run_on(threads);
    EXPECT_EQ(many.loss_history, one.loss_history) << threads << " threads";
    EXPECT_EQ(many.evaluations, one.evaluations) << threads << " threads";
    EXPECT_TRUE(at::equal(many.mu, one.mu)) << threads << " threads";
  }
}

TEST(TvrDart, ProgressStopsEarly) {
  DiscScene s = make_disc_scene(golden_angles(10), 16, {0.0, 0.02, 0.04}, true);
  TvrDartOptions o;
  o.iterations = 500;
  o.sirt_start_iterations = 20;
  int calls = 0;
  const TvrDartResult r = reconstruct_tvr_dart(s.problem, o, [&](int, int) { return ++calls < 2; });
  EXPECT_EQ(calls, 2);
  EXPECT_LE(r.iterations, 20);
  EXPECT_EQ(r.labels.sizes(), (std::vector<int64_t>{1, 16, 16}));
}

TEST(TvrDart, ValidateNamesTheBadOption) {
  auto expect_bad = [](TvrDartOptions o, const std::string& name) {
    try {
      o.validate();
      ADD_FAILURE() << "expected a failure for " << name;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  };
  TvrDartOptions o;
  EXPECT_NO_THROW(o.validate());
  o.sharpness = 0;
  expect_bad(o, "sharpness");
  o = {};
  o.tv_weight = -1;
  expect_bad(o, "tv_weight");
  o = {};
  o.huber_epsilon = 0;
  expect_bad(o, "huber_epsilon");
  o = {};
  o.history_size = 0;
  expect_bad(o, "history_size");
  o = {};
  o.iterations = -1;
  expect_bad(o, "iterations");
  o = {};
  o.sirt_start_iterations = -1;
  expect_bad(o, "sirt_start_iterations");
  o = {};
  o.estimate_gray_levels = true;
  o.estimation_iterations = 0;
  expect_bad(o, "estimation_iterations");
  DiscScene s = make_disc_scene(golden_angles(4), 8, {0.0, 0.02, 0.04}, true);
  o = {};
  o.initial_gray_levels = {0.0, 0.02};
  EXPECT_THROW(reconstruct_tvr_dart(s.problem, o), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
