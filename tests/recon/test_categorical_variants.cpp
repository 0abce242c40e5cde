// The design space of section 3 (surrogates x gradients x simplex handling x
// optimizers): the surrogate gradient against autograd, every combination
// lowering the loss while Theta stays on the simplex, and a converged state
// being a 1-flip local minimum.
#include <cmath>
#include <tuple>

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/autograd.h>

#include "recon/projector/cpu_ray_projector.h"
#include "recon/projector/differentiable_projection.h"
#include "recon/solvers/categorical_solver.h"
#include "tests/recon/disc_scene.h"

namespace dxct::recon {
namespace {

using test_scenes::DiscScene;

DiscScene make_scene(int views, int64_t n) {
  return test_scenes::make_disc_scene(test_scenes::golden_angles(views), n);
}

// A random state for the gradient checks on a scene's N voxels: Theta on
// the simplex (a leaf that autograd differentiates), random ray weights, the
// scene's depths, all in double.
struct GradientState {
  at::Tensor theta, w, tau, mu;
};

GradientState random_state(const DiscScene& s, uint64_t seed) {
  const int64_t n = s.projector->volume().voxel_count(), m = static_cast<int64_t>(s.problem.mu_per_mm.size());
  at::manual_seed(seed);
  const at::Tensor theta = at::rand({n, m}, at::kDouble);
  return {(theta / theta.sum(1, true)).detach().set_requires_grad(true),
          at::rand({s.projector->geometry().ray_count()}, at::kDouble), s.problem.tau.to(at::kDouble),
          at::tensor(s.problem.mu_per_mm, at::kDouble)};
}

TEST(SurrogateGradient, ClosedFormMatchesAutograd) {
  DiscScene s = make_scene(6, 10);
  const Projector& a = *s.projector;
  const std::vector<double> mu = s.problem.mu_per_mm;
  const int64_t n = 100;
  const auto [theta, w, tau, mu_t] = random_state(s, 5);
  const at::Tensor c = a.back_squared(w).reshape({-1});
  // J = (1/N) sum_i sum_k theta_ik L_i(k) with L_i(k) = sum_r w (e + d_ik A_ri)^2,
  // written as sum w e^2 + (1/N) sum_i c_i var_i.
  const at::Tensor mu_hat = at::matmul(theta, mu_t);
  const at::Tensor e = differentiable_forward(a, mu_hat).reshape({-1}) - tau;
  const at::Tensor var = at::matmul(theta, mu_t * mu_t) - mu_hat * mu_hat;
  const at::Tensor j = (w * e * e).sum() + (c * var).sum() / static_cast<double>(n);
  j.backward();
  const at::Tensor b = a.back(w * e.detach()).reshape({-1});
  const double scale = 0.7;
  const at::Tensor closed = expectation_surrogate_gradient(theta.detach(), b, c, mu, scale);
  const at::Tensor reference = scale * static_cast<double>(n) * theta.grad();
  EXPECT_LT((closed - reference).abs().max().item<double>(),
            1e-9 * reference.abs().max().item<double>());
}

// The same closed form against Eq. 7 evaluated literally, without the
// algebra above: J = (1/N) sum_i sum_k theta_ik L~_i(k), each L~_i(k) the
// loss of the expectation with voxel i set to material k, one projection
// each, differentiated by autograd through all of them: Eq. 8, its direct
// and its coupling terms.
TEST(SurrogateGradient, ClosedFormIsTheDerivativeOfEquationSevenTermByTerm) {
  DiscScene s = make_scene(4, 6);
  const Projector& a = *s.projector;
  const std::vector<double> mu = s.problem.mu_per_mm;
  const int64_t n = 36, m = 3;
  const auto [theta, w, tau, mu_t] = random_state(s, 9);
  const at::Tensor mu_hat = at::matmul(theta, mu_t);
  at::Tensor j = at::zeros({}, at::kDouble);
  for (int64_t i = 0; i < n; ++i) {
    const at::Tensor one_i = at::zeros({n}, at::kDouble).index_fill_(0, at::tensor({i}), 1.0);
    for (int64_t k = 0; k < m; ++k) {
      const at::Tensor x = mu_hat + one_i * (mu[k] - mu_hat[i]);
      const at::Tensor e = differentiable_forward(a, x).reshape({-1}) - tau;
      j = j + theta[i][k] * (w * e * e).sum();
    }
  }
  j = j / static_cast<double>(n);
  j.backward();
  const at::Tensor e = a.forward(mu_hat.detach()).reshape({-1}) - tau;
  const at::Tensor b = a.back(w * e).reshape({-1});
  const at::Tensor c = a.back_squared(w).reshape({-1});
  const double scale = 0.7;
  const at::Tensor closed = expectation_surrogate_gradient(theta.detach(), b, c, mu, scale);
  const at::Tensor reference = scale * static_cast<double>(n) * theta.grad();
  // The literal J and the simplified one agree on the simplex only (the
  // simplification uses sum_k theta_ik = 1), so their gradients agree along
  // it: up to a constant per voxel, which every simplex method removes.
  auto along_simplex = [](const at::Tensor& g) { return g - g.mean(1, true); };
  const at::Tensor diff = along_simplex(closed) - along_simplex(reference);
  EXPECT_LT(diff.abs().max().item<double>(), 1e-9 * along_simplex(reference).abs().max().item<double>());
}

using Combination = std::tuple<Surrogate, GradientKind, SimplexMethod, OptimizerKind>;

class EveryCombination : public ::testing::TestWithParam<Combination> {};

TEST_P(EveryCombination, LowersTheLossAndStaysOnTheSimplex) {
  const auto [surrogate, gradient, simplex, optimizer] = GetParam();
  DiscScene s = make_scene(8, 16);
  CategoricalOptions o;
  o.surrogate = surrogate;
  o.gradient = gradient;
  o.simplex = simplex;
  o.optimizer = optimizer;
  o.init = InitKind::uniform;
  o.iterations = 60;
  o.tv_weight = 0.01;
  o.learning_rate = optimizer == OptimizerKind::adam ? 0.02 : 0.005;
  // SGD has no step adaptation: the expectation surrogate's full gradient
  // is about N times the ideal one (its coupling term 2 N b mu), so scale.
  if (optimizer != OptimizerKind::adam && gradient == GradientKind::surrogate &&
      surrogate == Surrogate::expectation) {
    o.learning_rate /= 256.0;
  }
  CategoricalSolver solver(s.problem, o);
  const at::Tensor start = solver.theta().clone();
  const double data_before = solver.step().data_loss;
  const auto r = solver.run();
  ASSERT_TRUE(r.finite);
  EXPECT_LT((r.theta.sum(1) - 1).abs().max().item<double>(), 1e-5);
  EXPECT_GE(r.theta.min().item<double>(), 0.0);
  // The data term of the surrogate state went down.
  CategoricalSolver probe(s.problem, o);
  probe.set_theta(r.theta);
  const double data_after = probe.step().data_loss;
  if (simplex == SimplexMethod::projected && optimizer == OptimizerKind::adam &&
      gradient == GradientKind::ideal && surrogate == Surrogate::expectation) {
    // The paper's Fig. 5 ("fails with Adam"): the raw ideal gradient is
    // all-positive and Adam's per-coordinate normalization turns it into a
    // near-uniform shift that the projection cancels, so this pair barely
    // moves (here under 1e-6). It must not diverge. The other projected +
    // Adam runs must lower the loss like every other combination.
    EXPECT_LE(data_after, data_before * (1 + 1e-6));
    EXPECT_LT((r.theta - start).abs().max().item<double>(), 1e-3);
  } else {
    EXPECT_LT(data_after, data_before);
  }
}

INSTANTIATE_TEST_SUITE_P(
    DesignSpace, EveryCombination,
    ::testing::Combine(::testing::Values(Surrogate::expectation, Surrogate::mode, Surrogate::sample),
                       ::testing::Values(GradientKind::ideal, GradientKind::surrogate),
                       ::testing::Values(SimplexMethod::modified_natural, SimplexMethod::natural,
                                         SimplexMethod::projected, SimplexMethod::softmax),
                       ::testing::Values(OptimizerKind::adam, OptimizerKind::sgd,
                                         OptimizerKind::momentum)),
    [](const ::testing::TestParamInfo<Combination>& info) {
      std::string name = to_string(std::get<0>(info.param)) + "_" + to_string(std::get<1>(info.param)) +
                         "_" + to_string(std::get<2>(info.param)) + "_" + to_string(std::get<3>(info.param));
      for (char& ch : name)
        if (ch == '-') ch = '_';
      return name;
    });

class OneFlip : public ::testing::TestWithParam<double> {};

TEST_P(OneFlip, ConvergedStateIsAOneFlipLocalMinimum) {
  // Without TV the converged one-hot state must not be improvable by changing
  // any single voxel to any other material (supplement, section 1). With
  // noise (sd a fraction of the mean depth) the minimum is not the truth and
  // its loss not 0, so the check is not passed by the truth alone.
  DiscScene s = make_scene(5, 10);
  const double noise = GetParam();
  if (noise > 0) {
    at::manual_seed(11);
    const double mean = s.problem.tau.mean().item<double>();
    s.problem.tau = s.problem.tau + at::randn_like(s.problem.tau) * static_cast<float>(noise * mean);
  }
  CategoricalOptions o;
  o.tv_weight = 0.0;
  o.iterations = 3000;
  o.init = InitKind::uniform;
  CategoricalSolver solver(s.problem, o);
  const auto r = solver.run();
  ASSERT_GT(r.confident_fraction, 0.99);
  const at::Tensor mu = at::tensor(std::vector<double>{0.0, 0.02, 0.04});
  at::Tensor labels = r.labels.reshape({-1}).to(at::kLong);
  const at::Tensor tau = s.problem.tau.to(at::kDouble);
  auto loss_of = [&](const at::Tensor& l) {
    const at::Tensor e = s.projector->forward(mu.index_select(0, l)).reshape({-1}) - tau;
    return (e * e).sum().item<double>();
  };
  const double base = loss_of(labels);
  int improving = 0;
  for (int64_t i = 0; i < labels.numel(); ++i) {
    const int64_t own = labels[i].item<int64_t>();
    for (int64_t k = 0; k < 3; ++k) {
      if (k == own) continue;
      at::Tensor flipped = labels.clone();
      flipped[i] = k;
      if (loss_of(flipped) < base * (1 - 1e-9) - 1e-12) ++improving;
    }
  }
  EXPECT_EQ(improving, 0) << "loss " << base;
  if (noise > 0) {
    EXPECT_GT(base, 1e-3 * (tau * tau).sum().item<double>() * noise * noise);
  }
}

INSTANTIATE_TEST_SUITE_P(Convergence, OneFlip, ::testing::Values(0.0, 0.05),
                         [](const ::testing::TestParamInfo<double>& info) {
                           return info.param > 0 ? std::string("Noisy") : std::string("NoiseFree");
                         });

}  // namespace
}  // namespace dxct::recon
