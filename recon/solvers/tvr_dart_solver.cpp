#include "recon/solvers/tvr_dart_solver.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <string>

#include <ATen/ATen.h>
#include <torch/optim/lbfgs.h>

#include "recon/solvers/baseline_support.h"
#include "recon/solvers/tvr_dart_objective.h"

namespace dxct::recon {

void TvrDartOptions::validate() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument("tvr_dart." + what); };
  if (!(sharpness > 0) || !std::isfinite(sharpness)) {
    fail("sharpness (K) must be a finite number > 0, got " + std::to_string(sharpness));
  }
  if (!(tv_weight >= 0) || !std::isfinite(tv_weight)) {
    fail("tv_weight must be a finite number >= 0, got " + std::to_string(tv_weight));
  }
  if (!(huber_epsilon > 0)) fail("huber_epsilon must be > 0, got " + std::to_string(huber_epsilon));
  if (iterations < 0) fail("iterations must be >= 0, got " + std::to_string(iterations));
  if (history_size < 1) fail("history_size must be >= 1, got " + std::to_string(history_size));
  if (sirt_start_iterations < 0) {
    fail("sirt_start_iterations must be >= 0, got " + std::to_string(sirt_start_iterations));
  }
  if (estimate_gray_levels && estimation_iterations < 1) {
    fail("estimation_iterations must be >= 1 when estimate_gray_levels is set, got " +
         std::to_string(estimation_iterations));
  }
  for (double g : initial_gray_levels) {
    if (!std::isfinite(g)) fail("initial_gray_levels must be finite");
  }
  if (!(evaluations_per_iteration == 0 || evaluations_per_iteration >= 1) ||
      !std::isfinite(evaluations_per_iteration)) {
    fail("evaluations_per_iteration must be 0 (no limit) or >= 1, got " +
         std::to_string(evaluations_per_iteration));
  }
}

namespace {

constexpr int kChunk = 10;  // L-BFGS iterations per optimizer.step() call
int64_t lbfgs_iterations(torch::optim::LBFGS& opt) {
  int64_t n = 0;
  for (const auto& entry : opt.state()) {
    if (const auto* s = dynamic_cast<const torch::optim::LBFGSParamState*>(entry.second.get())) {
      n = std::max<int64_t>(n, s->n_iter());
    }
  }
  return n;
}

}  // namespace

TvrDartResult reconstruct_tvr_dart(const Problem& problem, const TvrDartOptions& o,
                                   const ProgressCallback& progress) {
  o.validate();
  const baselines::DataTerm d = baselines::make_data_term(problem);
  const VolumeGeometry& v = d.problem.projector->volume();
  const std::vector<double>& mu = d.problem.mu_per_mm;
  const int64_t m = static_cast<int64_t>(mu.size());
  if (!o.initial_gray_levels.empty() && static_cast<int64_t>(o.initial_gray_levels.size()) != m) {
    throw std::invalid_argument("tvr_dart.initial_gray_levels must have one value per material (" +
                                std::to_string(m) + "), got " +
                                std::to_string(o.initial_gray_levels.size()));
  }
  // Materials sorted by attenuation; the gray levels live in that order.
  std::vector<int64_t> order(static_cast<size_t>(m));
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return mu[a] < mu[b]; });
  const std::vector<double>& g0 = o.initial_gray_levels.empty() ? mu : o.initial_gray_levels;
  std::vector<float> gamma0;
  for (int64_t k : order) gamma0.push_back(static_cast<float>((g0[k] - d.mu_min) / d.mu_range));
  at::Tensor gamma = at::tensor(gamma0, at::kFloat);

  at::Tensor u = ((baselines::sirt_start(d, o.sirt_start_iterations) - d.mu_min) / d.mu_range)
                     .contiguous();
  TvrDartTerms terms;
  terms.sharpness = o.sharpness;
  terms.tv_weight = d.tv_factor * o.tv_weight;
  terms.huber_epsilon = o.huber_epsilon;

  TvrDartResult r;
  const int total = o.iterations + (o.estimate_gray_levels ? o.estimation_iterations : 0);
  int done = 0;
  bool stop = false;
  // One stage: L-BFGS over u (and gamma when joint) for `iterations`.
  auto run_stage = [&](int iterations, bool joint) {
    if (iterations == 0 || stop) return;
    u = u.detach().clone().set_requires_grad(true);
    gamma = gamma.detach().clone().set_requires_grad(joint);
    std::vector<at::Tensor> params{u};
    if (joint) params.push_back(gamma);
    torch::optim::LBFGS opt(params, torch::optim::LBFGSOptions(1.0)
                                        .max_iter(kChunk)
                                        .max_eval(kChunk * 25)
                                        .history_size(o.history_size)
                                        .tolerance_grad(1e-12)
                                        .tolerance_change(1e-12)
                                        .line_search_fn("strong_wolfe"));
    // Fixed gray levels on the CPU: F and dF/du in closed form (no graph).
    const bool closed_form = !joint && !d.problem.tau.is_cuda();
    double last = 0.0;
    auto closure = [&]() -> at::Tensor {
      ++r.evaluations;
      if (closed_form) {
        if (!u.grad().defined()) u.mutable_grad() = at::zeros_like(u);
        at::Tensor grad = u.mutable_grad();
        last = tvr_dart_value_and_gradient(d, u, gamma, terms, grad);
        return at::scalar_tensor(last, at::kDouble);
      }
      opt.zero_grad();
      at::Tensor loss = tvr_dart_objective(d, u, gamma, terms);
      loss.backward();
      last = loss.item<double>();
      return loss;
    };
    int stage_done = 0;
    const int evaluations_before = r.evaluations;
    const double budget = o.evaluations_per_iteration * iterations;
    while (stage_done < iterations) {
      if (budget > 0) {
        const double left = budget - (r.evaluations - evaluations_before);
        if (left < 1) {
          r.budget_reached = true;
          break;
        }
        // Within a chunk L-BFGS stops at max_eval (checked after each
        // iteration; one strong-Wolfe search takes at most 25 more).
        auto& lbfgs = static_cast<torch::optim::LBFGSOptions&>(opt.param_groups()[0].options());
        lbfgs.max_eval(static_cast<int64_t>(std::min<double>(kChunk * 25, left)));
      }
      const at::Tensor u_keep = u.detach().clone(), g_keep = gamma.detach().clone();
      const int64_t before = lbfgs_iterations(opt);
      opt.step(closure);
      const int64_t advanced = lbfgs_iterations(opt) - before;
      if (!std::isfinite(last) || !at::isfinite(u).all().item<bool>() ||
          !at::isfinite(gamma).all().item<bool>()) {
        r.finite = false;
        at::NoGradGuard no_grad;
        u.copy_(u_keep);
        gamma.copy_(g_keep);
        stop = true;
        break;
      }
      r.loss_history.push_back(last);
      stage_done += static_cast<int>(std::max<int64_t>(advanced, 1));
      done += static_cast<int>(std::max<int64_t>(advanced, 1));
      if (progress && !progress(std::min(done, total), total)) {
        stop = true;
        break;
      }
      if (advanced == 0) break;  // converged or stalled (tolerances)
    }
    u = u.detach();
    gamma = gamma.detach();
  };
  if (o.estimate_gray_levels) run_stage(o.estimation_iterations, true);
  run_stage(o.iterations, false);

  at::Tensor s;
  {
    at::NoGradGuard no_grad;
    s = soft_segmentation(u, gamma, o.sharpness);
  }
  r.mu = (d.mu_min + d.mu_range * s).to(at::kFloat).reshape({v.nz, v.ny, v.nx}).contiguous();
  r.gray_levels_per_mm.assign(static_cast<size_t>(m), 0.0);
  const at::Tensor g = gamma.to(at::kDouble);
  for (int64_t j = 0; j < m; ++j) {
    r.gray_levels_per_mm[order[j]] = d.mu_min + d.mu_range * g[j].item<double>();
  }
  // Labels: u thresholded at the midpoints t_j (S is monotonic and
  // S(t_j) ~ t_j, so this is also S thresholded at the midpoints).
  r.labels = threshold_labels(d.mu_min + d.mu_range * u.reshape({v.nz, v.ny, v.nx}),
                              r.gray_levels_per_mm);
  r.iterations = std::min(done, total);
  return r;
}

}  // namespace dxct::recon
