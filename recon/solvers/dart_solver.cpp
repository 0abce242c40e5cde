#include "recon/solvers/dart_solver.h"

#include <stdexcept>

#include <ATen/ATen.h>

#include "recon/solvers/sirt_solver.h"

namespace dxct::recon {

void DartOptions::validate() const {
  if (sirt_start_iterations < 0 || dart_iterations < 0 || sirt_iterations < 1) {
    throw std::invalid_argument(
        "dart: sirt_start_iterations and dart_iterations must be >= 0 and sirt_iterations >= 1");
  }
  if (!(free_probability >= 0 && free_probability <= 1)) {
    throw std::invalid_argument("dart.free_probability must be in [0, 1]");
  }
  if (!(smoothing >= 0 && smoothing <= 1)) throw std::invalid_argument("dart.smoothing must be in [0, 1]");
}

namespace {

// [1, 1, nz, ny, nx] or [1, 1, ny, nx] view for the pooling ops.
at::Tensor pool_view(const at::Tensor& x, const VolumeGeometry& v) {
  return v.is_2d() ? x.reshape({1, 1, v.ny, v.nx}) : x.reshape({1, 1, v.nz, v.ny, v.nx});
}

at::Tensor window_max(const at::Tensor& x, const VolumeGeometry& v) {
  const at::Tensor p = pool_view(x, v);
  const at::Tensor m = v.is_2d() ? at::max_pool2d(p, {3, 3}, {1, 1}, {1, 1})
                                 : at::max_pool3d(p, {3, 3, 3}, {1, 1, 1}, {1, 1, 1});
  return m.reshape({v.nz, v.ny, v.nx});
}

at::Tensor window_mean(const at::Tensor& x, const VolumeGeometry& v) {
  const at::Tensor p = pool_view(x, v);
  const at::Tensor m = v.is_2d() ? at::avg_pool2d(p, {3, 3}, {1, 1}, {1, 1}, false, false)
                                 : at::avg_pool3d(p, {3, 3, 3}, {1, 1, 1}, {1, 1, 1}, false, false);
  return m.reshape({v.nz, v.ny, v.nx});
}

}  // namespace

DartResult reconstruct_dart(const Problem& problem_in, const DartOptions& o,
                            const ProgressCallback& progress) {
  o.validate();
  const Problem problem = prepared(problem_in);
  const Projector& a = *problem.projector;
  const VolumeGeometry& v = a.volume();
  const at::Tensor& tau = problem.tau;
  const auto [lo, hi] = mu_range(problem.mu_per_mm);
  const at::Tensor back_weights = a.back(problem.weights);
  std::vector<float> mu_f(problem.mu_per_mm.begin(), problem.mu_per_mm.end());
  const at::Tensor mu = at::tensor(mu_f);

  SirtOptions so;
  so.iterations = o.sirt_start_iterations;
  at::Tensor x = SirtSolver(problem, so).run().mu;  // [nz, ny, nx]
  auto gen = at::make_generator<at::CPUGeneratorImpl>(o.seed);

  int done = 0;
  for (int it = 0; it < o.dart_iterations; ++it) {
    const at::Tensor labels = threshold_labels(x, problem.mu_per_mm).to(at::kLong);
    const at::Tensor s = mu.index_select(0, labels.reshape({-1})).reshape(x.sizes());
    const at::Tensor lf = labels.to(at::kFloat);
    const at::Tensor boundary = (window_max(lf, v) != -window_max(-lf, v));
    const at::Tensor random = at::rand(x.sizes(), gen, at::TensorOptions().dtype(at::kFloat)) <
                              static_cast<float>(o.free_probability);
    const at::Tensor free = (boundary | random).to(at::kFloat);
    const at::Tensor fixed = 1.0f - free;
    // Data left for the free voxels, and SIRT weights restricted to them.
    const at::Tensor rest = tau - a.forward(s * fixed).reshape({-1});
    const SirtWeights norm = sirt_weights(a, problem.weights, back_weights, free);
    at::Tensor xf = x * free;
    for (int k = 0; k < o.sirt_iterations; ++k) {
      const at::Tensor r = (rest - a.forward(xf).reshape({-1})) * norm.row_inv;
      xf = (xf + a.back(r).reshape(x.sizes()) * norm.col_inv).clamp(lo, hi) * free;
    }
    x = s * fixed + xf;
    const at::Tensor smooth = (1.0 - o.smoothing) * x + o.smoothing * window_mean(x, v);
    x = at::where(free > 0, smooth, x);
    ++done;
    if (progress && !progress(it + 1, o.dart_iterations)) break;
  }
  DartResult r;
  r.mu = x;
  r.labels = threshold_labels(x, problem.mu_per_mm);
  r.iterations = done;
  return r;
}

}  // namespace dxct::recon
