#include "recon/solvers/gumbel_softmax_solver.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>
#include <ATen/CPUGeneratorImpl.h>

#include "recon/solvers/baseline_support.h"

namespace dxct::recon {

void GumbelSoftmaxOptions::validate() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument("gumbel_softmax." + what); };
  if (!(learning_rate > 0) || !std::isfinite(learning_rate)) {
    fail("learning_rate must be a finite number > 0, got " + std::to_string(learning_rate));
  }
  if (iterations < 0) fail("iterations must be >= 0, got " + std::to_string(iterations));
  if (!(temperature_start > 0) || !std::isfinite(temperature_start)) {
    fail("temperature_start must be a finite number > 0, got " + std::to_string(temperature_start));
  }
  if (!(temperature_end > 0) || !(temperature_end <= temperature_start)) {
    fail("temperature_end must be in (0, temperature_start], got " + std::to_string(temperature_end));
  }
  if (!(tv_weight >= 0) || !std::isfinite(tv_weight)) {
    fail("tv_weight must be a finite number >= 0, got " + std::to_string(tv_weight));
  }
  if (!(tv_epsilon > 0)) fail("tv_epsilon must be > 0, got " + std::to_string(tv_epsilon));
  if (init_sirt_iterations < 0) {
    fail("init_sirt_iterations must be >= 0, got " + std::to_string(init_sirt_iterations));
  }
}

double gumbel_temperature(const GumbelSoftmaxOptions& o, int step) {
  const double f = o.iterations > 1 ? std::clamp(step / double(o.iterations - 1), 0.0, 1.0) : 1.0;
  return o.temperature_start * std::pow(o.temperature_end / o.temperature_start, f);
}

GumbelSoftmaxResult reconstruct_gumbel_softmax(const Problem& problem, const GumbelSoftmaxOptions& o,
                                               const ProgressCallback& progress) {
  o.validate();
  const baselines::DataTerm d = baselines::make_data_term(problem);
  const VolumeGeometry& v = d.problem.projector->volume();
  const int64_t m = static_cast<int64_t>(d.problem.mu_per_mm.size());
  const at::Tensor mu = baselines::mu_tensor(d.problem.mu_per_mm).reshape({m, 1});
  at::Tensor logits = at::log(baselines::soft_assignment(
                                  baselines::sirt_start(d, o.init_sirt_iterations),
                                  d.problem.mu_per_mm)
                                  .clamp_min(1e-6));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);
  const double tv_weight = d.tv_factor * o.tv_weight;
  auto objective = [&](const at::Tensor& l, int it) {
    // G = -log(-log U), U uniform in (0, 1) (clamped away from both ends).
    const at::Tensor uni = at::rand(l.sizes(), gen, at::TensorOptions().dtype(at::kFloat))
                               .clamp(1e-7, 1.0 - 1e-7);
    const at::Tensor g = -at::log(-at::log(uni));
    const at::Tensor log_theta = at::log_softmax(l, 1);
    const at::Tensor x = at::softmax((log_theta + g) / gumbel_temperature(o, it), 1);
    at::Tensor loss = baselines::data_loss(d, at::matmul(x, mu));
    if (tv_weight > 0) {
      loss = loss + tv_weight * baselines::smoothed_tv(at::exp(log_theta), v, o.tv_epsilon);
    }
    return loss;
  };
  baselines::AdamLoopOptions ao;
  ao.learning_rate = o.learning_rate;
  ao.iterations = o.iterations;
  const baselines::AdamLoopResult ar = baselines::adam_loop(logits, objective, {}, ao, progress);

  GumbelSoftmaxResult r;
  r.theta = at::softmax(logits, 1).contiguous();
  r.labels = baselines::argmax_labels(logits, v);
  r.iterations = ar.iterations;
  r.loss_history = ar.losses;
  r.finite = ar.finite;
  return r;
}

}  // namespace dxct::recon
