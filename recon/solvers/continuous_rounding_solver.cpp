#include "recon/solvers/continuous_rounding_solver.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>

#include "recon/solvers/baseline_support.h"

namespace dxct::recon {

void ContinuousRoundingOptions::validate() const {
  auto fail = [](const std::string& what) {
    throw std::invalid_argument("continuous_rounding." + what);
  };
  if (!(learning_rate > 0) || !std::isfinite(learning_rate)) {
    fail("learning_rate must be a finite number > 0, got " + std::to_string(learning_rate));
  }
  if (iterations < 0) fail("iterations must be >= 0, got " + std::to_string(iterations));
  if (!(tv_weight >= 0) || !std::isfinite(tv_weight)) {
    fail("tv_weight must be a finite number >= 0, got " + std::to_string(tv_weight));
  }
  if (!(tv_epsilon > 0)) fail("tv_epsilon must be > 0, got " + std::to_string(tv_epsilon));
  if (init_sirt_iterations < 0) {
    fail("init_sirt_iterations must be >= 0, got " + std::to_string(init_sirt_iterations));
  }
}

ContinuousRoundingResult reconstruct_continuous_rounding(const Problem& problem,
                                                         const ContinuousRoundingOptions& o,
                                                         const ProgressCallback& progress) {
  o.validate();
  const baselines::DataTerm d = baselines::make_data_term(problem);
  const VolumeGeometry& v = d.problem.projector->volume();
  at::Tensor u = ((baselines::sirt_start(d, o.init_sirt_iterations) - d.mu_min) / d.mu_range)
                     .clamp(0.0, 1.0);
  const double tv_weight = d.tv_factor * o.tv_weight;
  auto objective = [&](const at::Tensor& uu, int) {
    at::Tensor loss = baselines::data_loss(d, d.mu_min + d.mu_range * uu);
    if (tv_weight > 0) loss = loss + tv_weight * baselines::smoothed_tv(uu, v, o.tv_epsilon);
    return loss;
  };
  auto project = [](at::Tensor& uu) { uu.clamp_(0.0, 1.0); };
  baselines::AdamLoopOptions ao;
  ao.learning_rate = o.learning_rate;
  ao.iterations = o.iterations;
  const baselines::AdamLoopResult ar = baselines::adam_loop(u, objective, project, ao, progress);

  ContinuousRoundingResult r;
  r.mu = (d.mu_min + d.mu_range * u).reshape({v.nz, v.ny, v.nx}).contiguous();
  r.labels = threshold_labels(r.mu, d.problem.mu_per_mm);
  r.iterations = ar.iterations;
  r.loss_history = ar.losses;
  r.finite = ar.finite;
  return r;
}

}  // namespace dxct::recon
