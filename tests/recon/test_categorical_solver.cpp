// The fast closed-form gradient against a literal Listing-1 implementation,
// and end-to-end behaviour of the categorical solver on small scenes.
#include "recon/solvers/categorical_solver.h"

#include <cmath>
#include <cstdio>
#include <memory>
#include <utility>
#include <vector>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_ray_projector.h"
#include "recon/projector/kernel_geometry.h"
#include "recon/projector/ray_tracing.h"
#include "recon/solvers/sirt_solver.h"
#include "tests/recon/disc_scene.h"
#include "tests/support/verbose.h"

namespace dxct::recon {
namespace {

constexpr double kPi = 3.14159265358979323846;

ProjectionGeometry circular(GeometryType type, int n, int64_t cols, int64_t rows = 1) {
  CircularGeometry c;
  c.type = type;
  c.cols = cols;
  c.rows = rows;
  c.source_origin_mm = 50;
  c.origin_detector_mm = 30;
  for (int k = 0; k < n; ++k) c.angles_rad.push_back(0.1 + 2 * kPi * k / n);
  return expand(c);
}

using test_scenes::volume_of;

// Listing 1 of the paper, literally: per ray, pass 1 accumulates tau with the
// surrogate values, pass 2 evaluates every voxel's m clamped residuals.
// Returns g[i, k] = sum over rays through i of w_r (tau_i(k) - tau_ref)^2.
std::vector<double> listing1_gradient(const ProjectionGeometry& g, const VolumeGeometry& v,
                                      const std::vector<double>& mu_hat,
                                      const std::vector<double>& tau_ref,
                                      const std::vector<double>& w,
                                      const std::vector<double>& mu) {
  const auto grid = grid_desc(v);
  const auto projs = projection_descs(g);
  const size_t m = mu.size();
  std::vector<double> grad(static_cast<size_t>(v.voxel_count()) * m, 0.0);
  int64_t r = 0;
  for (size_t p = 0; p < projs.size(); ++p)
    for (int64_t row = 0; row < g.rows; ++row)
      for (int64_t col = 0; col < g.cols; ++col, ++r) {
        const auto ray = kernel::make_ray(projs[p], is_parallel(g.type), row, col, g.rows, g.cols);
        double tau = 0.0;
        kernel::trace(grid, ray, [&](int64_t i, double len) { tau += mu_hat[i] * len; });
        kernel::trace(grid, ray, [&](int64_t i, double len) {
          const double tau_base = tau - mu_hat[i] * len;
          for (size_t k = 0; k < m; ++k) {
            const double tau_k = tau_base + mu[k] * len;
            grad[i * m + k] += w[r] * (tau_k - tau_ref[r]) * (tau_k - tau_ref[r]);
          }
        });
      }
  return grad;
}

void expect_fast_gradient_matches_listing1(const ProjectionGeometry& g, const VolumeGeometry& v,
                                           bool mode_surrogate) {
  const std::vector<double> mu = {0.0, 0.013, 0.021, 0.05};
  const int64_t n = v.voxel_count(), m = 4;
  CpuRayProjector a(g, v);
  at::manual_seed(3);
  at::Tensor theta = at::rand({n, m}, at::kFloat);
  theta = theta / theta.sum(1, true);
  const at::Tensor mu_t = at::tensor(std::vector<float>(mu.begin(), mu.end()));
  const at::Tensor mu_hat = mode_surrogate ? mu_t.index_select(0, theta.argmax(1))
                                           : at::matmul(theta, mu_t);
  const at::Tensor tau_ref = a.forward(at::rand({n}, at::kFloat) * 0.05).reshape({-1});
  at::Tensor w = at::rand({g.ray_count()}, at::kFloat);
  w.index_put_({0}, 0.0f);  // a left-out ray
  const at::Tensor e = a.forward(mu_hat).reshape({-1}) - tau_ref;
  const at::Tensor b = a.back(w * e);
  const at::Tensor c = a.back_squared(w);
  const double scale = 0.37;
  const at::Tensor fast = modified_ideal_gradient(theta, mu_hat, b, c, mu, scale);

  auto to_vec = [](const at::Tensor& t) {
    const at::Tensor d = t.to(at::kDouble).contiguous().reshape({-1});
    return std::vector<double>(d.data_ptr<double>(), d.data_ptr<double>() + d.numel());
  };
  const auto th = to_vec(theta);
  const auto ref = listing1_gradient(g, v, to_vec(mu_hat), to_vec(tau_ref), to_vec(w), mu);
  double max_abs = 0.0, max_err = 0.0;
  const auto fast_v = to_vec(fast);
  for (int64_t i = 0; i < n; ++i) {
    double mean = 0.0;
    for (int64_t k = 0; k < m; ++k) mean += th[i * m + k] * ref[i * m + k];
    for (int64_t k = 0; k < m; ++k) {
      const double expected = scale * (ref[i * m + k] - mean);
      max_abs = std::max(max_abs, std::abs(expected));
      max_err = std::max(max_err, std::abs(expected - fast_v[i * m + k]));
    }
  }
  ASSERT_GT(max_abs, 0.0);
  EXPECT_LT(max_err / max_abs, 1e-5) << to_string(g.type) << " max err " << max_err
                                     << " of " << max_abs;
}

TEST(CategoricalGradient, MatchesListing1Parallel2d) {
  expect_fast_gradient_matches_listing1(circular(GeometryType::parallel2d, 9, 21), volume_of(1, 14, 16), false);
}
TEST(CategoricalGradient, MatchesListing1Fan2dModeSurrogate) {
  expect_fast_gradient_matches_listing1(circular(GeometryType::fan2d, 7, 25), volume_of(1, 15, 13), true);
}
TEST(CategoricalGradient, MatchesListing1Cone3d) {
  expect_fast_gradient_matches_listing1(circular(GeometryType::cone3d, 5, 13, 11), volume_of(6, 7, 8), false);
}

using test_scenes::accuracy;
using test_scenes::DiscScene;

// The shared disc scene (32^2) seen by `views` views evenly over 360 degrees.
DiscScene small_scene(int views) {
  return test_scenes::make_disc_scene(test_scenes::arc_angles(views, 360.0), 32);
}

TEST(CategoricalSolver, ReconstructsASmallSceneAndStaysOnTheSimplex) {
  DiscScene s = small_scene(12);
  CategoricalOptions o;
  o.iterations = 400;
  CategoricalSolver solver(s.problem, o);
  const auto r = solver.run();
  EXPECT_GT(accuracy(r.labels, s.truth), 0.98);
  EXPECT_TRUE(r.finite);
  EXPECT_LT((r.theta.sum(1) - 1).abs().max().item<double>(), 1e-5);
  EXPECT_GE(r.theta.min().item<double>(), 0.0);
  EXPECT_GT(r.mean_confidence, 0.95);
  EXPECT_LT(r.loss_history.back(), r.loss_history.front());
}

// The run ends once no label has changed for stable_label_steps steps, with
// the labels that running every iteration gives, and its progress bar full.
TEST(CategoricalSolver, StopsOnceTheLabelsHaveSettled) {
  DiscScene s = small_scene(12);
  CategoricalOptions o;
  o.iterations = 2000;
  o.stable_label_steps = 100;
  std::pair<int, int> last_progress{0, 0};
  const auto settled = CategoricalSolver(s.problem, o).run([&](int done, int total) {
    last_progress = {done, total};
    return true;
  });
  EXPECT_TRUE(settled.labels_stable);
  EXPECT_GE(settled.iterations, o.stable_label_steps);
  EXPECT_LT(settled.iterations, 1000);
  EXPECT_EQ(settled.iterations % kStableLabelCheckSteps, 0);
  EXPECT_EQ(static_cast<int>(settled.loss_history.size()), settled.iterations);
  EXPECT_EQ(last_progress, std::make_pair(2000, 2000));

  o.stable_label_steps = 0;  // every iteration
  const auto full = CategoricalSolver(s.problem, o).run();
  EXPECT_FALSE(full.labels_stable);
  EXPECT_EQ(full.iterations, 2000);
  EXPECT_TRUE(full.labels.equal(settled.labels));
  EXPECT_GT(accuracy(settled.labels, s.truth), 0.98);

  // A run shorter than the window runs in full.
  o.iterations = 60;
  o.stable_label_steps = 100;
  const auto short_run = CategoricalSolver(s.problem, o).run();
  EXPECT_FALSE(short_run.labels_stable);
  EXPECT_EQ(short_run.iterations, 60);
}

// keep_better_start: a run whose final labels fit the objective J worse than
// its start's (here a step size far too large) returns the start; a good run
// keeps its own labels; a warm start is not compared.
TEST(CategoricalSolver, KeepsTheStartWhenItsLabelsFitTheObjectiveBetter) {
  DiscScene s = small_scene(12);
  CategoricalOptions o;
  o.init = InitKind::sirt;
  o.init_sirt_iterations = 200;
  o.stable_label_steps = 0;
  o.iterations = 3;
  o.optimizer = OptimizerKind::sgd;
  o.learning_rate = 1e4;  // every voxel jumps at once, far past the minimum
  const CategoricalSolver start(s.problem, o);
  const at::Tensor start_labels = start.labels(), start_theta = start.theta().clone();

  const auto kept = CategoricalSolver(s.problem, o).run();
  EXPECT_TRUE(kept.start.kept);
  EXPECT_LT(kept.start.label_objective, kept.label_objective);
  EXPECT_TRUE(kept.labels.equal(start_labels));
  EXPECT_TRUE(kept.theta.allclose(start_theta, 0, 1e-6));
  EXPECT_EQ(kept.iterations, 3);
  EXPECT_DOUBLE_EQ(kept.residual, start.label_residual());

  o.keep_better_start = false;
  const auto bad = CategoricalSolver(s.problem, o).run();
  EXPECT_FALSE(bad.start.kept);
  EXPECT_TRUE(std::isnan(bad.label_objective));
  EXPECT_LT(accuracy(bad.labels, s.truth), accuracy(kept.labels, s.truth));

  o.keep_better_start = true;
  o.optimizer = CategoricalOptions().optimizer;
  o.learning_rate = CategoricalOptions().learning_rate;
  o.iterations = 400;
  const auto good = CategoricalSolver(s.problem, o).run();
  EXPECT_FALSE(good.start.kept);
  EXPECT_LT(good.label_objective, good.start.label_objective);
  EXPECT_GT(accuracy(good.labels, s.truth), 0.98);

  // A warm start: nothing to compare with. J at a vertex is the loss there.
  const int64_t m = static_cast<int64_t>(s.problem.mu_per_mm.size());
  const at::Tensor vertex = at::one_hot(good.labels.reshape({-1}).to(at::kLong), m).to(at::kFloat);
  o.iterations = 1;
  CategoricalSolver one(s.problem, o);
  one.set_theta(vertex);
  const double j = one.label_objective(vertex);
  const auto step = one.run();
  EXPECT_TRUE(std::isnan(step.start.label_objective));
  EXPECT_FALSE(step.start.kept);
  EXPECT_NEAR(step.loss_history.front(), j, 1e-5 * j);
}

// tv_backoffs: a noisy scene whose strong prior keeps the run mixed is run
// again from the same start with the TV weight times tv_backoff_factor, and
// that second run is the run a config with the weaker weight makes, kept
// because its labels fit J at the first weight better; a far weaker prior's
// labels fit it worse and are not kept; a clean scene converges and is not
// run again; a run its caller stops is not run again either; bad settings
// are refused.
TEST(CategoricalSolver, RunsAgainWithAWeakerPriorWhenTheRunStaysMixed) {
  DiscScene s = small_scene(12);
  const DiscScene clean = small_scene(12);
  at::manual_seed(3);
  const double mean = s.problem.tau.mean().item<double>();
  s.problem.tau = s.problem.tau + at::randn_like(s.problem.tau) * static_cast<float>(0.1 * mean);
  CategoricalOptions o;
  o.init = InitKind::sirt;
  o.stable_label_steps = 0;
  o.iterations = 300;
  o.tv_weight = 2.0;
  const auto mixed = CategoricalSolver(s.problem, o).run();
  ASSERT_LT(mixed.confident_fraction, kConvergedFraction) << "the scene no longer stays mixed";
  EXPECT_EQ(mixed.tv_backoffs, 0);

  o.tv_backoffs = 2;
  o.tv_backoff_factor = 0.1;
  const auto backed = CategoricalSolver(s.problem, o).run();
  CategoricalOptions weak = o;
  weak.tv_backoffs = 0;
  weak.tv_weight = 0.2;
  const auto direct = CategoricalSolver(s.problem, weak).run();
  ASSERT_GE(direct.confident_fraction, kConvergedFraction) << "the weaker prior no longer converges";
  EXPECT_EQ(backed.tv_backoffs, 1);  // converged after one: no second
  EXPECT_TRUE(backed.backoff_kept);
  EXPECT_NEAR(backed.tv_weight, 0.2, 1e-12);
  CategoricalSolver at_own_weight(s.problem, o);
  EXPECT_LT(backed.backoff_objective, at_own_weight.label_objective(mixed.theta));
  EXPECT_EQ(backed.iterations, 600);
  EXPECT_EQ(backed.loss_history.size(), 600u);
  EXPECT_TRUE(backed.labels.equal(direct.labels));
  EXPECT_NEAR(backed.confident_fraction, direct.confident_fraction, 1e-6);
  EXPECT_GT(accuracy(backed.labels, s.truth), accuracy(mixed.labels, s.truth));

  // A prior so weak that its labels follow the noise: they fit J at the
  // run's own weight worse, so the mixed run's labels are returned.
  CategoricalOptions too_weak = o;
  too_weak.tv_backoffs = 1;
  too_weak.tv_backoff_factor = 1e-4;
  const auto rejected = CategoricalSolver(s.problem, too_weak).run();
  EXPECT_EQ(rejected.tv_backoffs, 1);
  EXPECT_FALSE(rejected.backoff_kept);
  EXPECT_GT(rejected.backoff_objective, at_own_weight.label_objective(mixed.theta));
  EXPECT_NEAR(rejected.tv_weight, 2.0, 1e-12);
  EXPECT_EQ(rejected.iterations, 600);
  EXPECT_TRUE(rejected.labels.equal(mixed.labels));

  const auto converged = CategoricalSolver(clean.problem, weak).run();
  ASSERT_GE(converged.confident_fraction, kConvergedFraction);
  CategoricalOptions clean_backoff = weak;
  clean_backoff.tv_backoffs = 1;
  const auto once = CategoricalSolver(clean.problem, clean_backoff).run();
  EXPECT_EQ(once.tv_backoffs, 0);
  EXPECT_EQ(once.iterations, 300);
  EXPECT_TRUE(once.labels.equal(converged.labels));

  int calls = 0;
  const auto stopped = CategoricalSolver(s.problem, o).run([&](int, int) { return ++calls < 50; });
  EXPECT_EQ(stopped.tv_backoffs, 0);
  EXPECT_EQ(stopped.iterations, 50);

  o.tv_backoff_factor = 1.0;
  EXPECT_THROW(CategoricalSolver(s.problem, o), std::invalid_argument);
  o.tv_backoff_factor = 0.0;
  EXPECT_THROW(CategoricalSolver(s.problem, o), std::invalid_argument);
  o.tv_backoff_factor = 0.5;
  o.tv_backoffs = -1;
  EXPECT_THROW(CategoricalSolver(s.problem, o), std::invalid_argument);
}

// The TVR-DART start: in limited angle (90 degrees) it reaches what the SIRT
// start does not, and the automatic start is it for 2D limited-angle data.
TEST(CategoricalSolver, TvrDartStartHelpsInLimitedAngleAndIsTheAutomatic2dStart) {
  DiscScene s = test_scenes::make_disc_scene(test_scenes::arc_angles(20, 90.0), 48,
                                             {0.0, 0.02, 0.04}, true);
  auto run_with = [&](InitKind init) {
    CategoricalOptions o;
    o.iterations = 600;
    o.init = init;
    o.init_tvr_dart_iterations = 300;
    CategoricalSolver solver(s.problem, o);
    return solver.run();
  };
  const CategoricalResult sirt = run_with(InitKind::sirt);
  const CategoricalResult tvr = run_with(InitKind::tvr_dart);
  const CategoricalResult automatic = run_with(InitKind::automatic);
  const double a_sirt = accuracy(sirt.labels, s.truth), a_tvr = accuracy(tvr.labels, s.truth);
  std::printf("90 degrees, 20 views: SIRT start %.4f, TVR-DART start %.4f\n", a_sirt, a_tvr);
  EXPECT_GT(a_tvr, 0.98);
  EXPECT_GT(a_tvr, a_sirt + 0.01);
  EXPECT_TRUE(at::equal(automatic.labels, tvr.labels));
  EXPECT_LT((tvr.theta.sum(1) - 1).abs().max().item<double>(), 1e-5);
}

// The loss a one-iteration run reports (data + effective weight * TV) is the
// first step's data term plus `weight` times its TV.
void expect_reported_tv_weight(const Problem& problem, const CategoricalOptions& o, double weight) {
  ASSERT_EQ(o.iterations, 1);
  const CategoricalResult r = CategoricalSolver(problem, o).run();
  CategoricalSolver again(problem, o);
  const CategoricalStep step = again.step();
  ASSERT_GT(step.tv, 0.0);  // else the weight would not show in the loss
  EXPECT_NEAR(r.loss_history.front(), step.data_loss + weight * step.tv,
              1e-6 * (1 + std::abs(r.loss_history.front())));
}

// init_tvr_dart_tv_factor scales the TV weight after a TVR-DART start only.
TEST(CategoricalSolver, TvrDartTvFactorAppliesOnlyAfterTheTvrDartStart) {
  DiscScene s = small_scene(12);
  // The loss the solver reports (data + effective weight * TV) is what the
  // factor predicts after the TVR-DART start and does not move after SIRT's.
  CategoricalOptions o;
  o.iterations = 1;
  o.init = InitKind::tvr_dart;
  o.init_tvr_dart_iterations = 50;
  for (double factor : {0.0, 0.4, 1.0}) {
    o.init_tvr_dart_tv_factor = factor;
    expect_reported_tv_weight(s.problem, o, o.tv_weight * factor);
  }
  o.init = InitKind::sirt;
  o.init_tvr_dart_tv_factor = 0.0;
  const CategoricalResult sirt_zero = CategoricalSolver(s.problem, o).run();
  o.init_tvr_dart_tv_factor = 1.0;
  const CategoricalResult sirt_one = CategoricalSolver(s.problem, o).run();
  EXPECT_EQ(sirt_zero.loss_history, sirt_one.loss_history);
  o.init_tvr_dart_tv_factor = -0.5;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o.init_tvr_dart_tv_factor = 0.4;
  o.init_tvr_dart_tv_factor_3d = std::nan("");
  EXPECT_THROW(o.validate(), std::invalid_argument);
}

// A parallel-beam 3D scene of n^3 voxels (detector 1.6 n): a block of
// material 2 (off-centre) in material 1, three materials.
struct BlockScene3d {
  std::unique_ptr<CpuRayProjector> projector;
  Problem problem;
};

BlockScene3d block_scene_3d(const std::vector<double>& angles, int64_t n) {
  CircularGeometry c;
  c.type = GeometryType::parallel3d;
  c.cols = c.rows = static_cast<int>(n * 8 / 5);
  c.angles_rad = angles;
  VolumeGeometry v;
  v.nz = v.ny = v.nx = n;
  BlockScene3d b;
  b.projector = std::make_unique<CpuRayProjector>(expand(c), v);
  at::Tensor x = at::full({n, n, n}, 0.01f);
  x.slice(0, 3 * n / 10, 7 * n / 10).slice(1, n / 5, 3 * n / 5).slice(2, 2 * n / 5, 9 * n / 10).fill_(0.02f);
  b.problem.projector = b.projector.get();
  b.problem.tau = b.projector->forward(x).reshape({-1});
  b.problem.weights = at::ones_like(b.problem.tau);
  b.problem.mu_per_mm = {0.0, 0.01, 0.02};
  return b;
}

// In 3D the factor after the TVR-DART start is init_tvr_dart_tv_factor_3d
// (on top of the 3D dimension factor); in 2D the 3D one plays no part.
TEST(CategoricalSolver, TvrDartTvFactorIn3dIsItsOwn) {
  const BlockScene3d b = block_scene_3d(test_scenes::golden_angles(8), 8);
  const Problem& p = b.problem;
  CategoricalOptions o;
  o.iterations = 1;
  o.init = InitKind::tvr_dart;
  o.init_tvr_dart_iterations = 20;
  o.init_tvr_dart_tv_factor = 0.25;
  o.init_tvr_dart_tv_factor_3d = 0.75;
  expect_reported_tv_weight(p, o, o.tv_weight * tv_dimension_factor(b.projector->volume()) * 0.75);

  DiscScene s = small_scene(12);
  o.init_tvr_dart_iterations = 50;
  expect_reported_tv_weight(s.problem, o, o.tv_weight * 0.25);
}

// tv_ray_factor counts the rays that cross the volume and are measured
// (w > 0): 8 x 8 voxels, two views of 12 detector pixels, 8 of which cross.
TEST(CategoricalSolver, TvRayFactorIsTheReferenceOverMeasuredRaysPerVoxel) {
  DiscScene s = test_scenes::make_disc_scene({0.0, M_PI / 2}, 8);
  const Projector& a = *s.problem.projector;
  EXPECT_DOUBLE_EQ(tv_ray_factor(a, s.problem.weights, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(tv_ray_factor(a, s.problem.weights, 0.5), 0.5 * 64 / 16);
  at::Tensor w = s.problem.weights.clone();
  w.index_put_({at::indexing::Slice(2, 6)}, 0.0f);  // four crossing rays left out
  w.index_put_({0}, 0.0f);                          // and one that misses the volume
  EXPECT_DOUBLE_EQ(tv_ray_factor(a, w, 0.5), 0.5 * 64 / 12);
  w.zero_();
  EXPECT_TRUE(std::isfinite(tv_ray_factor(a, w, 0.5)));
}

// With the scaling on, the loss the solver reports carries tv_weight times
// the factor; a refined grid keeps the factor of the scan's grid.
TEST(CategoricalSolver, RaysPerVoxelScalingSetsTheTvWeight) {
  DiscScene s = small_scene(12);
  CategoricalOptions o;
  o.iterations = 1;
  o.tv_reference_rays_per_voxel = 0.3;
  const double factor = tv_ray_factor(*s.problem.projector, s.problem.weights, 0.3);
  ASSERT_NE(factor, 1.0);
  expect_reported_tv_weight(s.problem, o, o.tv_weight * factor);
  o.tv_reference_rays_per_voxel = -1;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o.tv_reference_rays_per_voxel = 0.25;
  VolumeGeometry scan;
  scan.ny = scan.nx = 8;
  const CategoricalOptions fine2 = refined_grid_options(o, 2, scan);
  EXPECT_DOUBLE_EQ(fine2.tv_weight, 2 * o.tv_weight);
  EXPECT_DOUBLE_EQ(fine2.tv_reference_rays_per_voxel, 0.25 / 4);
  scan.nz = 8;
  EXPECT_DOUBLE_EQ(refined_grid_options(o, 2, scan).tv_reference_rays_per_voxel, 0.25 / 8);
}

// The TVR-DART start runs with init_tvr_dart's options.
TEST(CategoricalSolver, TvrDartStartUsesItsOptions) {
  DiscScene s = small_scene(12);
  CategoricalOptions o;
  o.iterations = 1;
  o.init = InitKind::tvr_dart;
  o.init_tvr_dart_iterations = 30;
  const CategoricalResult plain = CategoricalSolver(s.problem, o).run();
  o.init_tvr_dart.sharpness = 1.0;
  o.init_tvr_dart.tv_weight = 1.0;
  const CategoricalResult changed = CategoricalSolver(s.problem, o).run();
  EXPECT_FALSE(at::allclose(plain.theta, changed.theta));
  o.init_tvr_dart.sharpness = -1.0;
  EXPECT_THROW(o.validate(), std::invalid_argument);
}

// A start made once (make_categorical_start) gives what the solver's own
// start gives, for runs that differ in the TV weight and the learning rate;
// one of another kind or size is refused.
TEST(CategoricalSolver, RunsFromAStartMadeOnceAsFromItsOwn) {
  DiscScene s = test_scenes::make_disc_scene(test_scenes::arc_angles(12, 90.0), 24,
                                             {0.0, 0.02, 0.04}, true);
  CategoricalOptions o;
  o.iterations = 200;
  o.init = InitKind::automatic;  // TVR-DART: a 90-degree arc
  o.init_tvr_dart_iterations = 40;
  const CategoricalStart start = make_categorical_start(s.problem, o);
  EXPECT_EQ(start.report.kind, InitKind::tvr_dart);
  EXPECT_GT(start.report.evaluations, 0);
  for (const double tv_weight : {0.02, 0.2}) {
    o.tv_weight = tv_weight;
    o.learning_rate = tv_weight;
    const CategoricalResult own = CategoricalSolver(s.problem, o).run();
    const CategoricalResult given = CategoricalSolver(s.problem, o, start).run();
    EXPECT_TRUE(at::equal(own.theta, given.theta)) << tv_weight;
    EXPECT_EQ(own.loss_history, given.loss_history);
    EXPECT_EQ(own.start.kind, given.start.kind);
    EXPECT_EQ(own.start.evaluations, given.start.evaluations);
    EXPECT_DOUBLE_EQ(own.start.label_objective, given.start.label_objective);
    EXPECT_EQ(own.start.kept, given.start.kept);
  }
  o.init = InitKind::sirt;
  try {
    CategoricalSolver(s.problem, o, start);
    ADD_FAILURE() << "a TVR-DART start was taken for a SIRT run";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("the given start is a tvr-dart start, but the options ask for sirt"),
              std::string::npos)
        << e.what();
  }
  o.init = InitKind::tvr_dart;
  CategoricalStart wrong = start;
  wrong.theta = start.theta.narrow(0, 0, 10);
  EXPECT_THROW(CategoricalSolver(s.problem, o, wrong), std::invalid_argument);
}

TEST(CategoricalSolver, AutomaticStartIsSirtForFullAngle2d) {
  DiscScene s = small_scene(12);
  auto theta_after_start = [&](InitKind init) {
    CategoricalOptions o;
    o.init = init;
    return CategoricalSolver(s.problem, o).theta().clone();
  };
  EXPECT_TRUE(at::equal(theta_after_start(InitKind::automatic), theta_after_start(InitKind::sirt)));
}

// In 3D as in 2D: SIRT for views all around, TVR-DART for a limited arc.
TEST(CategoricalSolver, AutomaticStartIn3dIsSirtForFullAngleAndTvrDartForLimitedAngle) {
  for (const bool limited : {false, true}) {
    const BlockScene3d b =
        block_scene_3d(limited ? test_scenes::arc_angles(12, 90.0) : test_scenes::golden_angles(12), 10);
    const Problem& p = b.problem;
    auto theta_after_start = [&](InitKind init) {
      CategoricalOptions o;
      o.init = init;
      o.init_tvr_dart_iterations = 50;
      return CategoricalSolver(p, o).theta().clone();
    };
    const at::Tensor automatic = theta_after_start(InitKind::automatic);
    const InitKind expected = limited ? InitKind::tvr_dart : InitKind::sirt;
    const InitKind other = limited ? InitKind::sirt : InitKind::tvr_dart;
    EXPECT_TRUE(at::equal(automatic, theta_after_start(expected))) << (limited ? "90 degrees" : "360 degrees");
    EXPECT_FALSE(at::equal(automatic, theta_after_start(other))) << (limited ? "90 degrees" : "360 degrees");
  }
}

// Known voxels (a scene's prior): they keep their material on the fused and
// the general update path, and what they tell the data term carries over to
// the free voxels (3 views over 90 degrees alone do not determine the disc).
TEST(CategoricalSolver, FixedVoxelsKeepTheirMaterialAndInformTheFreeOnes) {
  DiscScene s = test_scenes::make_disc_scene(test_scenes::arc_angles(3, 90.0), 32);
  const int64_t n = s.truth.numel();
  const at::Tensor every_other_row = (at::arange(n, at::kLong).div(32, "floor") % 2).eq(0);
  const at::Tensor fixed = at::where(every_other_row, s.truth, at::full_like(s.truth, -1));
  auto free_accuracy = [&](const at::Tensor& labels) {
    const at::Tensor l = labels.reshape({-1}).to(at::kLong);
    return l.eq(s.truth).logical_and(every_other_row.logical_not()).sum().item<double>() /
           every_other_row.logical_not().sum().item<double>();
  };
  for (const GradientKind gradient : {GradientKind::ideal, GradientKind::surrogate}) {
    CategoricalOptions o;  // ideal: the fused update; surrogate: the general path
    o.iterations = 300;
    o.gradient = gradient;
    const auto unfixed = CategoricalSolver(s.problem, o).run();
    CategoricalSolver solver(s.problem, o);
    solver.set_fixed_labels(fixed);
    const auto r = solver.run();
    ASSERT_TRUE(r.finite);
    const at::Tensor rows = at::nonzero(every_other_row).reshape({-1});
    const at::Tensor one_hot = at::one_hot(s.truth.index_select(0, rows), 3).to(at::kFloat);
    EXPECT_TRUE(at::equal(r.theta.index_select(0, rows), one_hot)) << to_string(gradient);
    EXPECT_GT(free_accuracy(r.labels), free_accuracy(unfixed.labels) + 0.02) << to_string(gradient);
    if (gradient == GradientKind::ideal) {
      EXPECT_GT(free_accuracy(r.labels), 0.99);
    }
    if (test_support::verbose()) {
      std::printf("%s: free voxels %.4f fixed, %.4f unfixed\n", to_string(gradient).c_str(),
                  free_accuracy(r.labels), free_accuracy(unfixed.labels));
    }
  }
  CategoricalSolver solver(s.problem, {});
  EXPECT_THROW(solver.set_fixed_labels(at::full({n - 1}, -1, at::kLong)), std::invalid_argument);
  EXPECT_THROW(solver.set_fixed_labels(at::full({n}, 3, at::kLong)), std::invalid_argument);
  EXPECT_THROW(solver.set_fixed_labels(at::full({n}, -2, at::kLong)), std::invalid_argument);
  solver.set_fixed_labels(at::Tensor());  // frees every voxel again
}

TEST(CategoricalSolver, SurvivesMaskedRaysAndEmptyRays) {
  DiscScene s = small_scene(5);
  const int64_t rays = s.projector->geometry().ray_count();
  Problem p{s.projector.get(), at::zeros({rays}), at::ones({rays}), s.problem.mu_per_mm, at::Tensor()};
  // Half the rays left out with NaN data: they must not matter.
  p.weights.slice(0, 0, rays / 2).fill_(0.0);
  p.tau.slice(0, 0, rays / 2).fill_(NAN);
  CategoricalOptions o;
  o.iterations = 50;
  const auto r = CategoricalSolver(p, o).run();
  EXPECT_TRUE(r.finite);
  // All-air data gives an all-air segmentation.
  EXPECT_EQ(r.labels.to(at::kLong).sum().item<int64_t>(), 0);
}

TEST(CategoricalSolver, RefusesDataWithoutAnyUsableRay) {
  DiscScene s = small_scene(3);
  const int64_t rays = s.projector->geometry().ray_count();
  Problem p{s.projector.get(), at::zeros({rays}), at::zeros({rays}), s.problem.mu_per_mm, at::Tensor()};
  EXPECT_THROW(CategoricalSolver(p, {}), std::invalid_argument);
}

TEST(CategoricalSolver, OptionsAreCheckedWithAllowedValues) {
  try {
    parse_surrogate("medain");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "unknown surrogate 'medain'; use one of: expectation, mode, sample");
  }
  CategoricalOptions o;
  o.learning_rate = -1;
  EXPECT_THROW(o.validate(), std::invalid_argument);
  o = CategoricalOptions{};
  o.stable_label_steps = -1;
  EXPECT_THROW(o.validate(), std::invalid_argument);
}

TEST(SirtSolver, ConvergesOnConsistentDataAndClamps) {
  DiscScene s = small_scene(40);
  SirtOptions o;
  o.iterations = 300;
  SirtSolver sirt(s.problem, o);
  const double r0 = sirt.residual();
  const auto r = sirt.run();
  EXPECT_LT(r.residual, 0.05 * r0);
  EXPECT_GE(r.mu.min().item<double>(), 0.0);
  EXPECT_LE(r.mu.max().item<double>(), 0.04 + 1e-7);
  EXPECT_GT(accuracy(r.labels, s.truth), 0.9);
}

TEST(Thresholding, UsesMidpointsOfUnsortedMaterials) {
  const at::Tensor x = at::tensor(std::vector<float>{0.0f, 0.009f, 0.011f, 0.031f, 0.05f});
  const at::Tensor l = threshold_labels(x, {0.02, 0.0, 0.04});
  const std::vector<int64_t> expected = {1, 1, 0, 2, 2};
  for (int i = 0; i < 5; ++i) EXPECT_EQ(l[i].item<int64_t>(), expected[i]) << i;
}

}  // namespace
}  // namespace dxct::recon
