// The fused update against the same step composed from separate pieces and
// libtorch's own optimizers (torch::optim::Adam / SGD).
#include "recon/solvers/categorical_update.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <torch/optim/adam.h>
#include <torch/optim/sgd.h>

#include "recon/solvers/simplex.h"
#include "recon/solvers/total_variation.h"

namespace dxct::recon {
namespace {

// mode: the surrogate values are the most likely material's mu (the mode
// surrogate), whose per-voxel terms -2 b dbar - c v in the closed form are
// not 0; the fused update leaves them out (the subtraction of <g, theta>
// removes them), the reference keeps them.
void check(OptimizerKind kind, bool natural, bool mode = false) {
  VolumeGeometry v;
  v.nz = 3;
  v.ny = 5;
  v.nx = 6;
  const int64_t n = v.voxel_count(), m = 4;
  const std::vector<double> mu = {0.0, 0.01, 0.025, 0.04};
  at::manual_seed(11);
  at::Tensor theta = at::rand({n, m});
  project_rows_to_simplex_(theta);
  const at::Tensor b = at::randn({n}), c = at::rand({n});
  const double scale = 3.0, tv_weight = 0.3, eps = 1e-3;
  const at::Tensor mu_t = at::tensor(std::vector<float>(mu.begin(), mu.end()));

  // Reference: separate pieces + torch::optim.
  at::Tensor ref = theta.clone().set_requires_grad(true);
  std::unique_ptr<torch::optim::Optimizer> opt;
  if (kind == OptimizerKind::adam) opt = std::make_unique<torch::optim::Adam>(std::vector<at::Tensor>{ref}, torch::optim::AdamOptions(0.02));
  if (kind == OptimizerKind::sgd) opt = std::make_unique<torch::optim::SGD>(std::vector<at::Tensor>{ref}, torch::optim::SGDOptions(0.02));
  if (kind == OptimizerKind::momentum)
    opt = std::make_unique<torch::optim::SGD>(std::vector<at::Tensor>{ref}, torch::optim::SGDOptions(0.02).momentum(0.9));

  // Fused.
  at::Tensor th = theta.clone(), next = at::empty_like(theta);
  at::Tensor m1 = at::zeros_like(theta), m2 = at::zeros_like(theta);
  at::Tensor mu_hat = at::matmul(th, mu_t).contiguous(), mu_hat_next = at::empty_like(mu_hat);
  std::vector<float> inv_norm(static_cast<size_t>(n));

  for (int step = 1; step <= 4; ++step) {
    {
      at::NoGradGuard guard;
      const at::Tensor r = ref.detach();
      const at::Tensor values = mode ? mu_t.index_select(0, r.argmax(1)) : at::matmul(r, mu_t);
      at::Tensor g = modified_ideal_gradient(r, values, b, c, mu, scale);
      total_variation_add_gradient(r, v, eps, tv_weight, g);
      const at::Tensor mean = (g * r).sum(1, true);
      g = natural ? r * (g - mean) : g - mean;
      ref.mutable_grad() = g;
      opt->step();
      at::Tensor rd = ref.detach();
      project_rows_to_simplex_(rd);
    }
    total_variation_inverse_norms(th.data_ptr<float>(), v, m, eps, inv_norm.data());
    if (mode) mu_hat = mu_t.index_select(0, th.argmax(1)).contiguous();
    FusedUpdate u;
    u.theta = th.data_ptr<float>();
    u.theta_next = next.data_ptr<float>();
    u.b = b.data_ptr<float>();
    u.c = c.data_ptr<float>();
    u.mu_hat = mu_hat.data_ptr<float>();
    u.mu_hat_next = mu_hat_next.data_ptr<float>();
    u.inv_norm = inv_norm.data();
    u.grid = {v.nz, v.ny, v.nx, m};
    u.mu = mu.data();
    u.scale = scale;
    u.tv_weight = tv_weight;
    u.natural = natural;
    u.optimizer.kind = kind;
    u.optimizer.learning_rate = 0.02;
    u.moment1 = m1.data_ptr<float>();
    u.moment2 = m2.data_ptr<float>();
    u.step = step;
    fused_categorical_update(u);
    std::swap(th, next);
    std::swap(mu_hat, mu_hat_next);
    const double diff = (th - ref.detach()).abs().max().item<double>();
    EXPECT_LT(diff, 2e-6) << to_string(kind) << " step " << step;
    EXPECT_LT((mu_hat - at::matmul(th, mu_t)).abs().max().item<double>(), 1e-7);
  }
  EXPECT_GT((th - theta).abs().max().item<double>(), 1e-3);  // it moved
}

TEST(FusedCategoricalUpdate, MatchesTorchAdam) { check(OptimizerKind::adam, false); }
TEST(FusedCategoricalUpdate, MatchesTorchSgd) { check(OptimizerKind::sgd, false); }
TEST(FusedCategoricalUpdate, MatchesTorchMomentumNatural) { check(OptimizerKind::momentum, true); }
TEST(FusedCategoricalUpdate, MatchesTheFullClosedFormWithTheModeSurrogate) {
  check(OptimizerKind::adam, false, true);
  check(OptimizerKind::sgd, true, true);
}

}  // namespace
}  // namespace dxct::recon
