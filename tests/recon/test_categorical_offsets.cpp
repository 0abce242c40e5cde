// Per-voxel per-material offsets (categorical_solver.h, OffsetOptions; paper
// section 4.3): the closed-form delta gradient against autograd in double
// precision, the fused step against the tensor formulas, and end-to-end
// behaviour on a phantom whose attenuation drifts from the nominal mu.
#include "recon/solvers/categorical_solver.h"

#include <cmath>
#include <vector>

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/autograd.h>

#include "recon/solvers/simplex.h"
#include "tests/recon/disc_scene.h"

namespace dxct::recon {
namespace {

using test_scenes::accuracy;
using test_scenes::make_disc_scene;

// The projector's matrix, densely in double: column i = A e_i.
at::Tensor dense_matrix(const Projector& a) {
  const int64_t n = a.volume().voxel_count();
  std::vector<at::Tensor> columns;
  for (int64_t i = 0; i < n; ++i) {
    at::Tensor e = at::zeros({n}, at::kFloat);
    e[i] = 1.0f;
    columns.push_back(a.forward(e.reshape({a.volume().nz, a.volume().ny, a.volume().nx})).reshape({-1}));
  }
  return at::stack(columns, 1).to(at::kDouble);
}

at::Tensor random_theta(int64_t n, int64_t m) {
  at::Tensor t = at::rand({n, m}, at::kDouble) + 0.05;
  return t / t.sum(1, true);
}

// L(delta) = s sum_r w_r (A mu_hat - tau)_r^2 + weight sum delta^2 / (2 sigma^2)
// through autograd, mu_hat the expectation (index undefined) or the chosen
// material's mu_k + delta_ik.
void expect_gradient_matches_autograd(const at::Tensor& index) {
  auto s = make_disc_scene(test_scenes::golden_angles(7), 6);
  const at::Tensor a = dense_matrix(*s.projector);
  const int64_t n = 36, m = 3;
  at::manual_seed(11);
  const at::Tensor theta = random_theta(n, m);
  const at::Tensor w = at::rand({a.size(0)}, at::kDouble) + 0.5;
  const at::Tensor tau = s.problem.tau.to(at::kDouble);
  const at::Tensor mu = at::tensor(s.problem.mu_per_mm, at::kDouble);
  const std::vector<double> sigma = {0.004, 0.007, 0.01};
  const double weight = 0.3, scale = 17.0;
  at::Tensor delta = (0.01 * at::randn({n, m}, at::kDouble)).set_requires_grad(true);

  const at::Tensor mu_hat =
      index.defined() ? (mu.index_select(0, index) + delta.gather(1, index.reshape({-1, 1})).reshape({-1}))
                      : at::matmul(theta, mu) + (theta * delta).sum(1);
  const at::Tensor e = at::matmul(a, mu_hat) - tau;
  const at::Tensor inv_var = at::tensor(sigma, at::kDouble).pow(-2).reshape({1, m});
  const at::Tensor loss = scale * (w * e * e).sum() + weight * (delta * delta * inv_var).sum() / 2;
  const at::Tensor reference = torch::autograd::grad({loss}, {delta})[0];

  const at::Tensor b = at::matmul(a.t(), w * e.detach());
  const at::Tensor closed = offset_gradient(theta, b, delta.detach(), sigma, weight, scale, index);
  EXPECT_EQ(closed.scalar_type(), at::kDouble);
  const double err = (closed - reference).abs().max().item<double>();
  EXPECT_LT(err, 1e-10 * (1.0 + reference.abs().max().item<double>())) << "max error " << err;
}

TEST(CategoricalOffsets, GradientMatchesAutogradExpectation) {
  expect_gradient_matches_autograd(at::Tensor());
}

TEST(CategoricalOffsets, GradientMatchesAutogradModeAndSample) {
  at::manual_seed(5);
  expect_gradient_matches_autograd(at::randint(0, 3, {36}, at::kLong));
}

// b = A^T (w o (A mu_hat - tau)) for the solver's state.
at::Tensor back_residual(const Problem& p, const at::Tensor& mu_hat) {
  const Projector& a = *p.projector;
  const auto& v = a.volume();
  const at::Tensor e = a.forward(mu_hat.reshape({v.nz, v.ny, v.nx})).reshape({-1}) - p.tau;
  return a.back(p.weights * e).reshape({-1});
}

// Two SGD steps of the fused update against the tensor formulas: theta by the
// modified ideal gradient with candidates mu_k + delta_ik, delta by
// delta - lr sigma^2 dL/ddelta (SGD on z = delta / sigma).
TEST(CategoricalOffsets, FusedSgdStepsMatchClosedForm) {
  auto s = make_disc_scene(test_scenes::golden_angles(12), 12);
  CategoricalOptions o;
  o.init = InitKind::sirt;
  o.init_sirt_iterations = 5;
  o.tv_weight = 0.0;
  o.optimizer = OptimizerKind::sgd;
  o.learning_rate = 0.05;
  o.offsets.enabled = true;
  o.offsets.weight = 0.2;
  o.offsets.sigma_per_mm = {0.002, 0.004, 0.006};
  o.offsets.learning_rate = 0.5;
  CategoricalSolver solver(s.problem, o);
  const at::Tensor c = s.projector->back_squared(s.problem.weights).reshape({-1});
  const at::Tensor mu = at::tensor(std::vector<float>{0.0f, 0.02f, 0.04f});
  const at::Tensor var = at::tensor(o.offsets.sigma_per_mm, at::kDouble).pow(2).to(at::kFloat).reshape({1, 3});
  for (int it = 0; it < 2; ++it) {
    const at::Tensor theta = solver.theta().clone();
    const at::Tensor delta = solver.offsets().clone();
    const at::Tensor mu_hat = at::matmul(theta, mu) + (theta * delta).sum(1);
    const at::Tensor b = back_residual(s.problem, mu_hat);
    at::Tensor g = modified_ideal_gradient(theta, mu_hat, b, c, s.problem.mu_per_mm, solver.data_scale(), delta);
    g = g - (g * theta).sum(1, true);
    at::Tensor theta_next = theta - o.learning_rate * g;
    project_rows_to_simplex_(theta_next);
    const at::Tensor delta_next =
        delta - o.offsets.learning_rate * var *
                    offset_gradient(theta, b, delta, o.offsets.sigma_per_mm, o.offsets.weight, solver.data_scale());
    const CategoricalStep step = solver.step();
    const double prior = 0.5 * o.offsets.weight * (delta * delta / var).sum().item<double>();
    EXPECT_NEAR(step.offset_prior, prior, 1e-5 * prior + 1e-12);
    EXPECT_TRUE(at::allclose(solver.theta(), theta_next, 1e-4, 1e-6)) << "step " << it;
    EXPECT_TRUE(at::allclose(solver.offsets(), delta_next, 1e-4, 1e-9)) << "step " << it;
    EXPECT_GT(delta_next.abs().max().item<double>(), 1e-6);  // the offsets do move
  }
}

// Adam's first step moves every z = delta / sigma by learning_rate against
// the sign of its gradient.
TEST(CategoricalOffsets, FusedAdamFirstStepIsSignStep) {
  auto s = make_disc_scene(test_scenes::golden_angles(12), 12);
  CategoricalOptions o;
  o.init_sirt_iterations = 5;
  o.offsets.enabled = true;
  o.offsets.sigma_per_mm = {0.003};
  o.offsets.learning_rate = 0.1;
  CategoricalSolver solver(s.problem, o);
  const at::Tensor theta = solver.theta().clone();
  const at::Tensor mu = at::tensor(std::vector<float>{0.0f, 0.02f, 0.04f});
  const at::Tensor b = back_residual(s.problem, at::matmul(theta, mu));
  const at::Tensor g = offset_gradient(theta, b, solver.offsets(), {0.003, 0.003, 0.003}, o.offsets.weight,
                                       solver.data_scale());
  solver.step();
  const at::Tensor expected = -0.1 * 0.003 * at::sign(g);
  const at::Tensor moved = g.abs() > 1e-3 * g.abs().max();  // clear of Adam's epsilon
  EXPECT_TRUE(at::allclose(solver.offsets().masked_select(moved), expected.masked_select(moved), 1e-3, 1e-8));
}

TEST(CategoricalOffsets, OptionsAreValidated) {
  auto s = make_disc_scene(test_scenes::golden_angles(8), 8);
  auto message = [&](CategoricalOptions o) -> std::string {
    try {
      CategoricalSolver solver(s.problem, o);
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "";
  };
  CategoricalOptions o;
  o.offsets.enabled = true;
  o.offsets.sigma_per_mm = {0.01, 0.02};
  EXPECT_NE(message(o).find("offsets.sigma_per_mm has 2 values for 3 materials"), std::string::npos);
  o.offsets.sigma_per_mm = {-1.0};
  EXPECT_NE(message(o).find("offsets.sigma_per_mm"), std::string::npos);
  o.offsets.sigma_per_mm = {};
  o.offsets.weight = 0.0;
  EXPECT_NE(message(o).find("offsets.weight"), std::string::npos);
  o.offsets.weight = 0.1;
  o.gradient = GradientKind::surrogate;
  EXPECT_NE(message(o).find("offsets.enabled needs gradient 'ideal' (got 'surrogate')"), std::string::npos);
  o.gradient = GradientKind::ideal;
  o.simplex = SimplexMethod::softmax;
  EXPECT_NE(message(o).find("simplex 'modified-natural' or 'natural' (got 'softmax')"), std::string::npos);
  o.simplex = SimplexMethod::natural;
  EXPECT_EQ(message(o), "");
  // Off: no tensors.
  CategoricalSolver off(s.problem, CategoricalOptions{});
  EXPECT_FALSE(off.offsets().defined());
  EXPECT_FALSE(off.run().offsets.defined());
}

// A disc scene whose true attenuation drifts smoothly across the image
// (cupping: lower in the centre, higher at the rim), as beam hardening does.
test_scenes::DiscScene drift_scene(int64_t n, int views, double depth) {
  auto s = make_disc_scene(test_scenes::golden_angles(views), n);
  const at::Tensor yy = at::linspace(-1, 1, n, at::kFloat).reshape({n, 1});
  const at::Tensor xx = at::linspace(-1, 1, n, at::kFloat).reshape({1, n});
  const at::Tensor drift = (1.0 - depth + 2.0 * depth * (yy * yy + xx * xx) / 2.0).reshape({-1});
  const at::Tensor mu = at::tensor(std::vector<float>{0.0f, 0.02f, 0.04f});
  const at::Tensor truth_mu = mu.index_select(0, s.truth) * drift;
  s.problem.tau = s.projector->forward(truth_mu.reshape({1, n, n})).reshape({-1});
  return s;
}

CategoricalOptions drift_options() {
  CategoricalOptions o;
  o.iterations = 300;
  o.learning_rate = 0.05;
  return o;
}

// Cupping of 20% (the disc's centre at 0.8 mu), 12 views: the offsets absorb
// the drift (measured: accuracy 0.894 without, 0.970 with the defaults, sigma
// = half the smallest gap; 0.98 with sigma = the gap).
TEST(CategoricalOffsets, DriftPhantomSegmentedBetterWithOffsets) {
  auto s = drift_scene(32, 12, 0.2);
  CategoricalOptions o = drift_options();
  const CategoricalResult off = CategoricalSolver(s.problem, o).run();
  o.offsets.enabled = true;
  const CategoricalResult on = CategoricalSolver(s.problem, o).run();
  const double acc_off = accuracy(off.labels, s.truth), acc_on = accuracy(on.labels, s.truth);
  EXPECT_GT(acc_on, acc_off + 0.04) << "off " << acc_off << " on " << acc_on;
  EXPECT_GT(acc_on, 0.95);
  // The loss (data + TV + prior) decreases; theta stays on the simplex.
  ASSERT_EQ(on.loss_history.size(), 300u);
  EXPECT_LT(on.loss_history.back(), 0.5 * on.loss_history.front());
  // (The expectation's loss is not what the ideal gradient descends: as theta
  // hardens it rises again without offsets, 13.5 at step 50 to 21.7 at 300;
  // with them it settles, 14.151 from step 200 on.)
  EXPECT_LT(on.loss_history[299], 1.001 * on.loss_history[200]);
  EXPECT_LT((on.theta.sum(1) - 1).abs().max().item<double>(), 1e-5);
  EXPECT_GE(on.theta.min().item<double>(), 0.0);
  // The centre's acrylic offsets are negative (cupping), mean |delta| > 0.
  EXPECT_GT(on.mean_abs_offset_per_mm, 1e-4);
  const int64_t centre = 16 * 32 + 16;
  const int64_t label = s.truth[centre].item<int64_t>();
  EXPECT_LT(on.offsets[centre][label].item<double>(), -1e-3);
  EXPECT_TRUE(on.finite);
}

// With offsets on, a run stops only once neither the labels nor the offsets
// (by more than kStableOffsetFraction sigma) have moved for the window: here
// the labels settle while the offsets, slowed down, still drift.
TEST(CategoricalOffsets, RunStopsOnlyOnceTheOffsetsHaveSettledToo) {
  auto s = drift_scene(32, 12, 0.2);
  CategoricalOptions o = drift_options();
  o.iterations = 4000;
  o.stable_label_steps = 100;
  o.offsets.enabled = true;
  o.offsets.learning_rate = 2e-3;
  CategoricalSolver solver(s.problem, o);
  const double sigma = 0.5 * 0.02;  // half the smallest gap
  struct Check {
    int step;
    at::Tensor labels, offsets;
  };
  std::vector<Check> checks{{0, solver.labels(), solver.offsets().clone()}};
  const auto r = solver.run([&](int done, int total) {
    if (done % kStableLabelCheckSteps == 0 && done < total) {
      checks.push_back({done, solver.labels(), solver.offsets().clone()});
    }
    return true;
  });
  ASSERT_TRUE(r.labels_stable) << r.iterations << " steps";
  // The check that stopped the run (it ends before reporting that step).
  checks.push_back({r.iterations, r.labels, r.offsets});
  // Where a stop on the labels alone would have come: the first check whose
  // labels no check of the window before it changed.
  const auto labels_settled_at = [&](size_t c) {
    for (size_t b = 0; b < c; ++b) {
      if (checks[c].step - checks[b].step > o.stable_label_steps) continue;
      if (!checks[b].labels.equal(checks[c].labels)) return false;
    }
    return checks[c].step >= o.stable_label_steps;
  };
  size_t labels_only = 0;
  while (labels_only < checks.size() && !labels_settled_at(labels_only)) ++labels_only;
  ASSERT_LT(labels_only, checks.size());
  EXPECT_LT(checks[labels_only].step + 100, r.iterations) << "the offsets did not hold the run";
  // At the stop, the window's offsets moved by at most the tolerance.
  for (const Check& c : checks) {
    if (r.iterations - c.step > o.stable_label_steps) continue;
    EXPECT_TRUE(c.labels.equal(r.labels)) << c.step;
    EXPECT_LE((c.offsets - r.offsets).abs().max().item<double>(), kStableOffsetFraction * sigma * 2.0001) << c.step;
  }
}

// A prior so strong that delta stays at (nearly) 0 (measured: 3e-11 /mm): on
// a well-posed scan (48 views, no drift) the labels are those of the run
// without offsets, theta nearly so.
TEST(CategoricalOffsets, HugeWeightEqualsNoOffsets) {
  auto s = make_disc_scene(test_scenes::golden_angles(48), 32);
  CategoricalOptions o = drift_options();
  const CategoricalResult off = CategoricalSolver(s.problem, o).run();
  o.offsets.enabled = true;
  o.offsets.weight = 1e8;
  const CategoricalResult on = CategoricalSolver(s.problem, o).run();
  const double sigma = 0.5 * 0.02;
  EXPECT_LT(on.offsets.abs().max().item<double>(), 1e-3 * sigma);
  EXPECT_TRUE(at::equal(on.labels, off.labels)) << (on.labels != off.labels).sum().item<int64_t>();
  EXPECT_LT((on.theta - off.theta).abs().max().item<double>(), 0.05);
}

// The sweep of docs/offsets.md (a measurement, not a check; run with
// --gtest_also_run_disabled_tests --gtest_filter='*DriftSweep').
TEST(CategoricalOffsets, DISABLED_DriftSweep) {
  for (double depth : {0.2, 0.3, 0.4}) {
    for (int views : {12, 24}) {
      auto s = drift_scene(32, views, depth);
      CategoricalOptions o = drift_options();
      const double off = accuracy(CategoricalSolver(s.problem, o).run().labels, s.truth);
      printf("depth %.1f views %d off %.3f", depth, views, off);
      for (double fraction : {0.25, 0.5, 1.0}) {
        o.offsets.enabled = true;
        o.offsets.sigma_fraction = fraction;
        printf(" | sigma %.2f gap %.3f", fraction, accuracy(CategoricalSolver(s.problem, o).run().labels, s.truth));
      }
      printf("\n");
    }
  }
}

}  // namespace
}  // namespace dxct::recon
