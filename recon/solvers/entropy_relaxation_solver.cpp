#include "recon/solvers/entropy_relaxation_solver.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>

#include "recon/solvers/baseline_support.h"
#include "recon/solvers/simplex.h"

namespace dxct::recon {

void EntropyRelaxationOptions::validate() const {
  auto fail = [](const std::string& what) {
    throw std::invalid_argument("entropy_relaxation." + what);
  };
  if (!(learning_rate > 0) || !std::isfinite(learning_rate)) {
    fail("learning_rate must be a finite number > 0, got " + std::to_string(learning_rate));
  }
  if (iterations < 0) fail("iterations must be >= 0, got " + std::to_string(iterations));
  if (!(tv_weight >= 0) || !std::isfinite(tv_weight)) {
    fail("tv_weight must be a finite number >= 0, got " + std::to_string(tv_weight));
  }
  if (!(tv_epsilon > 0)) fail("tv_epsilon must be > 0, got " + std::to_string(tv_epsilon));
  if (!(entropy_weight >= 0) || !std::isfinite(entropy_weight)) {
    fail("entropy_weight must be a finite number >= 0, got " + std::to_string(entropy_weight));
  }
  if (!(entropy_ramp > 0 && entropy_ramp <= 1)) {
    fail("entropy_ramp must be in (0, 1], got " + std::to_string(entropy_ramp));
  }
  if (init_sirt_iterations < 0) {
    fail("init_sirt_iterations must be >= 0, got " + std::to_string(init_sirt_iterations));
  }
}

EntropyRelaxationResult reconstruct_entropy_relaxation(const Problem& problem,
                                                       const EntropyRelaxationOptions& o,
                                                       const ProgressCallback& progress) {
  o.validate();
  const baselines::DataTerm d = baselines::make_data_term(problem);
  const VolumeGeometry& v = d.problem.projector->volume();
  const int64_t m = static_cast<int64_t>(d.problem.mu_per_mm.size());
  const at::Tensor mu = baselines::mu_tensor(d.problem.mu_per_mm).reshape({m, 1});
  at::Tensor theta = baselines::soft_assignment(
      baselines::sirt_start(d, o.init_sirt_iterations), d.problem.mu_per_mm);
  const double tv_weight = d.tv_factor * o.tv_weight;
  const double ramp = std::max(1.0, o.entropy_ramp * o.iterations);
  auto objective = [&](const at::Tensor& th, int it) {
    at::Tensor loss = baselines::data_loss(d, at::matmul(th, mu));
    if (tv_weight > 0) loss = loss + tv_weight * baselines::smoothed_tv(th, v, o.tv_epsilon);
    const double beta = o.entropy_weight * std::min(1.0, it / ramp);
    if (beta > 0) {
      // theta log theta -> 0 at 0; the clamp keeps log and its gradient finite.
      loss = loss - beta * (th * at::log(th.clamp_min(1e-8))).sum();
    }
    return loss;
  };
  auto project = [](at::Tensor& th) { project_rows_to_simplex_(th); };
  baselines::AdamLoopOptions ao;
  ao.learning_rate = o.learning_rate;
  ao.iterations = o.iterations;
  const baselines::AdamLoopResult ar = baselines::adam_loop(theta, objective, project, ao, progress);

  EntropyRelaxationResult r;
  r.theta = theta.contiguous();
  r.labels = baselines::argmax_labels(theta, v);
  r.iterations = ar.iterations;
  r.loss_history = ar.losses;
  r.finite = ar.finite;
  return r;
}

}  // namespace dxct::recon
