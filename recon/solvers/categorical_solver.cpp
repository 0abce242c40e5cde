#include "recon/solvers/categorical_solver.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <torch/optim/adam.h>
#include <torch/optim/sgd.h>

#include "recon/solvers/categorical_update.h"
#include "recon/solvers/measured_rays.h"
#include "recon/solvers/simplex.h"
#include "recon/solvers/sirt_solver.h"
#include "recon/solvers/total_variation.h"
#include "recon/solvers/tvr_dart_solver.h"

namespace dxct::recon {

namespace {

// A volume is treated as 3D (TV over three axes) when every axis has more
// than one voxel.
bool has_three_axes(const VolumeGeometry& volume) {
  return volume.nx > 1 && volume.ny > 1 && volume.nz > 1;
}

template <class E>
E parse_enum(const std::string& name, const char* what,
             const std::vector<std::pair<const char*, E>>& table) {
  std::string allowed;
  for (const auto& [key, value] : table) {
    if (name == key) return value;
    allowed += (allowed.empty() ? "" : ", ") + std::string(key);
  }
  throw std::invalid_argument("unknown " + std::string(what) + " '" + name +
                              "'; use one of: " + allowed);
}

template <class E>
std::string enum_name(E value, const std::vector<std::pair<const char*, E>>& table) {
  for (const auto& [key, v] : table) {
    if (v == value) return key;
  }
  return "unknown";
}

const std::vector<std::pair<const char*, Surrogate>> kSurrogates = {
    {"expectation", Surrogate::expectation}, {"mode", Surrogate::mode},
    {"sample", Surrogate::sample}};
const std::vector<std::pair<const char*, SimplexMethod>> kSimplex = {
    {"modified-natural", SimplexMethod::modified_natural},
    {"natural", SimplexMethod::natural},
    {"projected", SimplexMethod::projected},
    {"softmax", SimplexMethod::softmax}};
const std::vector<std::pair<const char*, GradientKind>> kGradients = {
    {"ideal", GradientKind::ideal}, {"surrogate", GradientKind::surrogate}};
const std::vector<std::pair<const char*, OptimizerKind>> kOptimizers = {
    {"adam", OptimizerKind::adam}, {"sgd", OptimizerKind::sgd},
    {"momentum", OptimizerKind::momentum}};
const std::vector<std::pair<const char*, InitKind>> kInits = {
    {"sirt", InitKind::sirt}, {"uniform", InitKind::uniform}, {"tvr-dart", InitKind::tvr_dart},
    {"auto", InitKind::automatic}};
const std::vector<std::pair<const char*, DataNormalization>> kNormalizations = {
    {"range", DataNormalization::range}, {"gap", DataNormalization::gap}};

}  // namespace

Surrogate parse_surrogate(const std::string& n) { return parse_enum(n, "surrogate", kSurrogates); }
SimplexMethod parse_simplex_method(const std::string& n) {
  return parse_enum(n, "simplex method", kSimplex);
}
OptimizerKind parse_optimizer(const std::string& n) { return parse_enum(n, "optimizer", kOptimizers); }
InitKind parse_init(const std::string& n) { return parse_enum(n, "init", kInits); }
GradientKind parse_gradient(const std::string& n) { return parse_enum(n, "gradient", kGradients); }
std::string to_string(GradientKind v) { return enum_name(v, kGradients); }
std::string to_string(Surrogate v) { return enum_name(v, kSurrogates); }
std::string to_string(SimplexMethod v) { return enum_name(v, kSimplex); }
std::string to_string(OptimizerKind v) { return enum_name(v, kOptimizers); }
std::string to_string(InitKind v) { return enum_name(v, kInits); }
DataNormalization parse_normalization(const std::string& n) {
  return parse_enum(n, "normalization", kNormalizations);
}
std::string to_string(DataNormalization v) { return enum_name(v, kNormalizations); }

double tv_dimension_factor(const VolumeGeometry& volume, bool ray_scaled) {
  if (!has_three_axes(volume)) return 1.0;
  return ray_scaled ? 0.4 : 0.2;
}

double tvr_dart_start_tv_factor(const CategoricalOptions& options, const VolumeGeometry& volume) {
  return has_three_axes(volume) ? options.init_tvr_dart_tv_factor_3d : options.init_tvr_dart_tv_factor;
}

CategoricalOptions refined_grid_options(CategoricalOptions options, int refinement, const VolumeGeometry& scan_volume) {
  options.tv_weight *= refinement;
  options.tv_reference_rays_per_voxel /= std::pow(static_cast<double>(refinement), scan_volume.is_2d() ? 2 : 3);
  return options;
}

double tv_ray_factor(const Projector& projector, const at::Tensor& weights, double reference) {
  if (reference == 0) return 1.0;
  const auto& vol = projector.volume();
  const at::Tensor length = projector.forward(at::ones({vol.nz, vol.ny, vol.nx}, at::kFloat));
  const at::Tensor measured = length.reshape({-1}).gt(0).logical_and(weights.reshape({-1}).gt(0));
  const double rays = measured.sum().item<double>();
  return reference * static_cast<double>(vol.voxel_count()) / std::max(rays, 1.0);
}

double normalization_gap(const std::vector<double>& mu, DataNormalization normalization) {
  const auto [lo, hi] = mu_range(mu);
  if (normalization == DataNormalization::range) return hi - lo;
  std::vector<double> sorted = mu;
  std::sort(sorted.begin(), sorted.end());
  double gap = hi - lo;
  for (size_t k = 1; k < sorted.size(); ++k) gap = std::min(gap, sorted[k] - sorted[k - 1]);
  return gap;
}

void CategoricalOptions::validate() const {
  auto positive = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v)) {
      throw std::invalid_argument(std::string(name) + " must be a positive number, got " +
                                  std::to_string(v));
    }
  };
  positive(learning_rate, "learning_rate");
  positive(tv_epsilon, "tv_epsilon");
  // The TV kernels square ε in single precision: below about 1e-19 it is 0,
  // and flat regions' gradients turn into inf and NaN.
  if (tv_epsilon < 1e-12) {
    std::ostringstream value;
    value << tv_epsilon;
    throw std::invalid_argument("tv_epsilon " + value.str() +
                                " is too small for single precision; use 1e-12 or more (default 0.001)");
  }
  if (!(tv_weight >= 0) || !std::isfinite(tv_weight)) {
    throw std::invalid_argument("tv_weight must be >= 0, got " + std::to_string(tv_weight));
  }
  if (iterations < 0) throw std::invalid_argument("iterations must be >= 0");
  if (stable_label_steps < 0) {
    throw std::invalid_argument("stable_label_steps must be >= 0 (0: run every iteration), got " +
                                std::to_string(stable_label_steps));
  }
  if (tv_backoffs < 0) throw std::invalid_argument("tv_backoffs must be >= 0 (0: never), got " + std::to_string(tv_backoffs));
  if (!(tv_backoff_factor > 0 && tv_backoff_factor < 1)) {
    throw std::invalid_argument("tv_backoff_factor must be in (0, 1), got " + std::to_string(tv_backoff_factor));
  }
  if (init_sirt_iterations < 0) throw std::invalid_argument("init_sirt_iterations must be >= 0");
  if (init_tvr_dart_iterations < 1) {
    throw std::invalid_argument("init_tvr_dart_iterations must be >= 1");
  }
  if (!(tv_reference_rays_per_voxel >= 0) || !std::isfinite(tv_reference_rays_per_voxel)) {
    throw std::invalid_argument("tv_reference_rays_per_voxel must be >= 0 (0: no scaling), got " +
                                std::to_string(tv_reference_rays_per_voxel));
  }
  for (const auto& [name, value] : {std::pair{"init_tvr_dart_tv_factor", init_tvr_dart_tv_factor},
                                     std::pair{"init_tvr_dart_tv_factor_3d", init_tvr_dart_tv_factor_3d}}) {
    if (!(value >= 0) || !std::isfinite(value)) {
      throw std::invalid_argument(std::string(name) + " must be >= 0, got " + std::to_string(value));
    }
  }
  if (!(momentum >= 0 && momentum < 1)) throw std::invalid_argument("momentum must be in [0, 1)");
  init_tvr_dart.validate();
  if (!offsets.enabled) return;
  if (!(offsets.weight > 0) || !std::isfinite(offsets.weight)) {
    throw std::invalid_argument("offsets.weight must be a positive number (the prior's lambda_delta), got " +
                                std::to_string(offsets.weight));
  }
  positive(offsets.learning_rate, "offsets.learning_rate");
  if (offsets.sigma_per_mm.empty()) positive(offsets.sigma_fraction, "offsets.sigma_fraction");
  for (double sigma : offsets.sigma_per_mm) positive(sigma, "offsets.sigma_per_mm entries");
  if (gradient != GradientKind::ideal) {
    throw std::invalid_argument("offsets.enabled needs gradient 'ideal' (got '" + to_string(gradient) +
                                "'); use gradient 'ideal' or set offsets.enabled false");
  }
  if (simplex != SimplexMethod::modified_natural && simplex != SimplexMethod::natural) {
    throw std::invalid_argument("offsets.enabled needs simplex 'modified-natural' or 'natural' (got '" +
                                to_string(simplex) + "'); use one of those or set offsets.enabled false");
  }
}

std::vector<double> OffsetOptions::sigmas(const std::vector<double>& mu) const {
  const size_t m = mu.size();
  if (sigma_per_mm.empty()) {
    const double gap = normalization_gap(mu, DataNormalization::gap);
    if (!(gap > 0)) {
      throw std::invalid_argument(
          "offsets.sigma_per_mm is empty and two materials share one mu, so sigma_fraction * gap is 0; "
          "give offsets.sigma_per_mm");
    }
    return std::vector<double>(m, sigma_fraction * gap);
  }
  if (sigma_per_mm.size() == 1) return std::vector<double>(m, sigma_per_mm[0]);
  if (sigma_per_mm.size() != m) {
    throw std::invalid_argument("offsets.sigma_per_mm has " + std::to_string(sigma_per_mm.size()) +
                                " values for " + std::to_string(m) +
                                " materials; give one for all or one per material");
  }
  return sigma_per_mm;
}

at::Tensor modified_ideal_gradient(const at::Tensor& theta_in, const at::Tensor& mu_hat_in,
                                   const at::Tensor& b_in, const at::Tensor& c_in,
                                   const std::vector<double>& mu, double scale,
                                   const at::Tensor& offsets_in) {
  const at::Tensor theta = theta_in.contiguous();
  const at::Tensor offsets =
      offsets_in.defined() ? offsets_in.to(theta.scalar_type()).contiguous() : at::zeros_like(theta);
  const at::Tensor mu_hat = mu_hat_in.reshape({-1}).to(theta.scalar_type()).contiguous();
  const at::Tensor b = b_in.reshape({-1}).to(theta.scalar_type()).contiguous();
  const at::Tensor c = c_in.reshape({-1}).to(theta.scalar_type()).contiguous();
  const int64_t n = theta.size(0), m = theta.size(1);
  at::Tensor g = at::empty_like(theta);
  AT_DISPATCH_FLOATING_TYPES(theta.scalar_type(), "modified_ideal_gradient", [&] {
    const scalar_t* th = theta.data_ptr<scalar_t>();
    const scalar_t* mh = mu_hat.data_ptr<scalar_t>();
    const scalar_t* bp = b.data_ptr<scalar_t>();
    const scalar_t* cp = c.data_ptr<scalar_t>();
    scalar_t* gp = g.data_ptr<scalar_t>();
    const scalar_t* op = offsets.data_ptr<scalar_t>();
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, 2048),
                      [&](const tbb::blocked_range<int64_t>& r) {
                        double d[64];
                        for (int64_t i = r.begin(); i != r.end(); ++i) {
                          const double bi = bp[i], ci = cp[i];
                          double dbar = 0.0, v = 0.0;
                          for (int64_t k = 0; k < m; ++k) {
                            d[k] = mu[k] + static_cast<double>(op[i * m + k]) -
                                   static_cast<double>(mh[i]);
                            const double t = th[i * m + k];
                            dbar += t * d[k];
                            v += t * d[k] * d[k];
                          }
                          for (int64_t k = 0; k < m; ++k) {
                            gp[i * m + k] = static_cast<scalar_t>(
                                scale * (2.0 * bi * (d[k] - dbar) + ci * (d[k] * d[k] - v)));
                          }
                        }
                      });
  });
  return g;
}

at::Tensor expectation_surrogate_gradient(const at::Tensor& theta, const at::Tensor& b,
                                          const at::Tensor& c, const std::vector<double>& mu,
                                          double scale) {
  const int64_t n = theta.size(0), m = theta.size(1);
  const at::Tensor mu_t =
      at::tensor(std::vector<double>(mu.begin(), mu.end())).to(theta.scalar_type()).reshape({1, m});
  const at::Tensor mu_hat = at::matmul(theta, mu_t.reshape({m, 1}));  // [N, 1]
  const at::Tensor bb = b.reshape({n, 1}).to(theta.scalar_type());
  const at::Tensor cc = c.reshape({n, 1}).to(theta.scalar_type());
  return scale * (2.0 * static_cast<double>(n) * bb * mu_t + cc * (mu_t * mu_t - 2.0 * mu_hat * mu_t));
}

at::Tensor offset_gradient(const at::Tensor& theta, const at::Tensor& b, const at::Tensor& offsets,
                           const std::vector<double>& sigma, double weight, double scale,
                           const at::Tensor& surrogate_index) {
  const int64_t n = theta.size(0), m = theta.size(1);
  if (static_cast<int64_t>(sigma.size()) != m) throw std::invalid_argument("offset_gradient: one sigma per material");
  const at::Tensor dmu_ddelta =
      surrogate_index.defined()
          ? at::one_hot(surrogate_index.reshape({-1}).to(at::kLong), m).to(theta.scalar_type())
          : theta;
  const at::Tensor inv_var =
      at::tensor(sigma, at::kDouble).pow(-2).to(theta.scalar_type()).reshape({1, m});
  return 2.0 * scale * b.reshape({n, 1}).to(theta.scalar_type()) * dmu_ddelta +
         weight * offsets.to(theta.scalar_type()) * inv_var;
}

namespace {

// Theta of a start from a continuous reconstruction x ([N, 1], 1/mm): a
// soft assignment to the materials nearest x.
at::Tensor start_theta(const Problem& problem, const at::Tensor& x) {
  const int64_t m = static_cast<int64_t>(problem.mu_per_mm.size());
  std::vector<float> mu_f(problem.mu_per_mm.begin(), problem.mu_per_mm.end());
  const double gap = normalization_gap(problem.mu_per_mm, DataNormalization::gap);
  const at::Tensor z = (x - at::tensor(mu_f, at::kFloat).reshape({1, m})) / gap;
  return at::softmax(-(z * z), 1);
}

CategoricalStart start_of_prepared(const Problem& problem, const CategoricalOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  const int64_t n = problem.projector->volume().voxel_count();
  const int64_t m = static_cast<int64_t>(problem.mu_per_mm.size());
  const InitKind kind = resolved_start(problem, options);
  if (kind == InitKind::tvr_dart) {
    TvrDartOptions to = options.init_tvr_dart;
    to.iterations = options.init_tvr_dart_iterations;
    const TvrDartResult r = reconstruct_tvr_dart(problem, to);
    return categorical_start_from_tvr_dart(problem, r, elapsed());
  }
  CategoricalStart start;
  start.report.kind = kind;
  if (kind == InitKind::sirt) {
    SirtOptions so;
    so.iterations = options.init_sirt_iterations;
    SirtSolver sirt(problem, so);
    const SirtResult r = sirt.run();
    start.theta = start_theta(problem, r.mu.reshape({n, 1}));
    start.report.iterations = r.iterations;
  } else {
    start.theta = at::full({n, m}, 1.0 / static_cast<double>(m), at::kFloat);
  }
  start.report.seconds = elapsed();
  return start;
}

}  // namespace

InitKind resolved_start(const Problem& problem, const CategoricalOptions& options) {
  InitKind kind = options.init;
  if (kind == InitKind::automatic) {
    const bool limited_angle = largest_view_gap_rad(problem.projector->geometry()) > kLimitedAngleGapRad;
    kind = limited_angle ? InitKind::tvr_dart : InitKind::sirt;
  }
  if (kind == InitKind::sirt && options.init_sirt_iterations == 0) kind = InitKind::uniform;
  return kind;
}

CategoricalStart categorical_start_from_tvr_dart(const Problem& problem, const TvrDartResult& run, double seconds) {
  const int64_t n = problem.projector->volume().voxel_count();
  if (!run.mu.defined() || run.mu.numel() != n) {
    throw std::invalid_argument("categorical_start_from_tvr_dart: the TVR-DART run has " +
                                std::to_string(run.mu.defined() ? run.mu.numel() : 0) + " values, the problem " +
                                std::to_string(n) + " voxels; give the run made on this problem");
  }
  CategoricalStart start;
  start.report.kind = InitKind::tvr_dart;
  start.report.iterations = run.iterations;
  start.report.evaluations = run.evaluations;
  start.report.budget_reached = run.budget_reached;
  start.report.seconds = seconds;
  start.theta = start_theta(problem, run.mu.reshape({n, 1}));
  return start;
}

CategoricalStart make_categorical_start(const Problem& problem, const CategoricalOptions& options) {
  options.validate();
  return start_of_prepared(prepared(problem), options);
}

CategoricalSolver::CategoricalSolver(const Problem& problem, CategoricalOptions options)
    : CategoricalSolver(problem, std::move(options), nullptr) {}

CategoricalSolver::CategoricalSolver(const Problem& problem, CategoricalOptions options,
                                     const CategoricalStart& start)
    : CategoricalSolver(problem, std::move(options), &start) {}

CategoricalSolver::CategoricalSolver(const Problem& problem, CategoricalOptions options,
                                     const CategoricalStart* start)
    : problem_(prepared(problem)), options_(options) {
  options_.validate();
  if (problem_.mu_per_mm.size() > 64) throw std::invalid_argument("at most 64 materials");
  std::vector<float> mu_f(problem_.mu_per_mm.begin(), problem_.mu_per_mm.end());
  mu_ = at::tensor(mu_f, at::kFloat);
  c_ = problem_.squared_backprojection.defined()
           ? problem_.squared_backprojection
           : problem_.projector->back_squared(problem_.weights).reshape({-1}).contiguous();
  const double gap = normalization_gap(problem_.mu_per_mm, options_.normalization);
  const double c_mean = c_.mean().item<double>();
  require_measured_rays(c_mean);
  scale_ = 1.0 / (c_mean * gap * gap);
  // One tv_weight for 2D and 3D: a volume's TV term is scaled by
  // tv_dimension_factor (categorical_solver.h says how it was measured).
  const auto& vol = problem_.projector->volume();
  tv_weight_ = options_.tv_weight * tv_dimension_factor(vol, options_.tv_reference_rays_per_voxel > 0) *
               tv_ray_factor(*problem_.projector, problem_.weights, options_.tv_reference_rays_per_voxel);
  if (options_.offsets.enabled) {
    sigma_ = options_.offsets.sigmas(problem_.mu_per_mm);
    delta_ = at::zeros({vol.voxel_count(), static_cast<int64_t>(problem_.mu_per_mm.size())}, at::kFloat);
  }
  if (start) {
    const InitKind asked = resolved_start(problem_, options_);
    if (start->report.kind != asked) {
      throw std::invalid_argument("the given start is a " + to_string(start->report.kind) +
                                  " start, but the options ask for " + to_string(asked) +
                                  "; make it with make_categorical_start and these options");
    }
    set_theta(start->theta);  // checks its size
    start_ = start->report;
  } else {
    const CategoricalStart made = start_of_prepared(problem_, options_);
    set_theta(made.theta);
    start_ = made.report;
  }
  start_.label_objective = NAN;
  start_.kept = false;
  if (start_.kind == InitKind::tvr_dart) {
    tv_weight_ *= tvr_dart_start_tv_factor(options_, vol);
  }
  if (options_.keep_better_start && start_.kind != InitKind::uniform) start_theta_ = theta_.clone();
}

CategoricalSolver::~CategoricalSolver() = default;

void CategoricalSolver::set_theta(const at::Tensor& theta) {
  const int64_t n = problem_.projector->volume().voxel_count();
  const int64_t m = static_cast<int64_t>(problem_.mu_per_mm.size());
  if (theta.dim() != 2 || theta.size(0) != n || theta.size(1) != m) {
    throw std::invalid_argument("theta must be [" + std::to_string(n) + ", " +
                                std::to_string(m) + "]");
  }
  theta_ = theta.detach().to(at::kFloat).contiguous().clone();
  start_theta_ = at::Tensor();  // a warm start replaces the constructor's
  project_rows_to_simplex_(theta_);
  restart_from_theta();
}

void CategoricalSolver::restart_from_theta() {
  mu_hat_ = at::matmul(theta_, mu_).contiguous();
  if (delta_.defined()) mu_hat_.add_((theta_ * delta_).sum(1));
  apply_fixed();
  reset_optimizer();
}

void CategoricalSolver::set_fixed_labels(const at::Tensor& labels) {
  if (!labels.defined()) {
    fixed_index_ = fixed_theta_ = fixed_mu_ = at::Tensor();
    return;
  }
  const int64_t n = problem_.projector->volume().voxel_count();
  const int64_t m = static_cast<int64_t>(problem_.mu_per_mm.size());
  const at::Tensor l = labels.to(at::kLong).reshape({-1}).contiguous();
  if (l.numel() != n) {
    throw std::invalid_argument("fixed labels: one per voxel expected (" + std::to_string(n) +
                                "), got " + std::to_string(l.numel()));
  }
  if (l.numel() > 0 && (l.min().item<int64_t>() < -1 || l.max().item<int64_t>() >= m)) {
    throw std::invalid_argument("fixed labels must be -1 (free) or a material index 0.." +
                                std::to_string(m - 1));
  }
  const at::Tensor fixed = l.ge(0);
  fixed_index_ = at::nonzero(fixed).reshape({-1}).contiguous();
  const at::Tensor material = l.index_select(0, fixed_index_);
  fixed_theta_ = at::one_hot(material, m).to(at::kFloat).contiguous();
  fixed_mu_ = mu_.index_select(0, material).contiguous();
  apply_fixed();
}

void CategoricalSolver::apply_fixed() {
  if (!fixed_index_.defined() || fixed_index_.numel() == 0) return;
  theta_.index_copy_(0, fixed_index_, fixed_theta_);
  at::Tensor mu = fixed_mu_;
  if (delta_.defined()) mu = mu + (fixed_theta_ * delta_.index_select(0, fixed_index_)).sum(1);
  mu_hat_.index_copy_(0, fixed_index_, mu);
}

void CategoricalSolver::reset_optimizer() {
  moment1_ = at::zeros_like(theta_);
  moment2_ = options_.optimizer == OptimizerKind::adam ? at::zeros_like(theta_) : at::Tensor();
  theta_next_ = at::empty_like(theta_);
  mu_hat_next_ = at::empty_like(mu_hat_);
  optimizer_steps_ = 0;
  if (delta_.defined()) {
    delta_moment1_ = at::zeros_like(delta_);
    delta_moment2_ = options_.optimizer == OptimizerKind::adam ? at::zeros_like(delta_) : at::Tensor();
    offset_steps_ = 0;
  }
  optimizer_.reset();
  if (!fused_path()) {
    param_ = options_.simplex == SimplexMethod::softmax ? at::log(theta_ + 1e-6) : theta_.clone();
    param_.set_requires_grad(true);
    std::vector<at::Tensor> params{param_};
    switch (options_.optimizer) {
      case OptimizerKind::adam:
        optimizer_ = std::make_unique<torch::optim::Adam>(
            params, torch::optim::AdamOptions(options_.learning_rate));
        break;
      case OptimizerKind::sgd:
        optimizer_ = std::make_unique<torch::optim::SGD>(
            params, torch::optim::SGDOptions(options_.learning_rate));
        break;
      case OptimizerKind::momentum:
        optimizer_ = std::make_unique<torch::optim::SGD>(
            params, torch::optim::SGDOptions(options_.learning_rate).momentum(options_.momentum));
        break;
    }
  }
}

bool CategoricalSolver::fused_path() const {
  return options_.gradient == GradientKind::ideal &&
         (options_.simplex == SimplexMethod::modified_natural ||
          options_.simplex == SimplexMethod::natural);
}

double CategoricalSolver::general_update(const at::Tensor& mu_hat, const at::Tensor& b,
                                         double residual) {
  at::NoGradGuard no_grad;
  const Projector& a = *problem_.projector;
  const int64_t n = theta_.size(0), m = theta_.size(1);
  at::Tensor g;
  if (options_.gradient == GradientKind::surrogate && options_.surrogate == Surrogate::expectation) {
    g = expectation_surrogate_gradient(theta_, b, c_, problem_.mu_per_mm, scale_).contiguous();
  } else {
    g = modified_ideal_gradient(theta_, mu_hat, b, c_, problem_.mu_per_mm, scale_);
    if (options_.simplex == SimplexMethod::projected) {
      // The raw ideal gradient: add back <g, theta>_i = s (C + 2 dbar b + v c)
      // with C = sum_r w_r e_r^2 (the part every candidate shares).
      const at::Tensor d = mu_.reshape({1, m}) - mu_hat.reshape({n, 1});
      const at::Tensor dbar = (theta_ * d).sum(1);
      const at::Tensor v = (theta_ * d * d).sum(1);
      g.add_((scale_ * (residual + 2.0 * dbar * b + v * c_)).reshape({n, 1}));
    }
  }
  const double tv = total_variation_add_gradient(theta_, a.volume(), options_.tv_epsilon, tv_weight_, g);
  const at::Tensor mean = (g * theta_).sum(1, true);
  switch (options_.simplex) {
    case SimplexMethod::modified_natural: g = g - mean; break;
    case SimplexMethod::natural:
    case SimplexMethod::softmax: g = theta_ * (g - mean); break;  // softmax: chain rule
    case SimplexMethod::projected: break;
  }
  param_.mutable_grad() = g;
  optimizer_->step();
  if (options_.simplex == SimplexMethod::softmax) {
    theta_ = at::softmax(param_.detach(), 1).contiguous();
  } else {
    at::Tensor p = param_.detach();
    project_rows_to_simplex_(p);
    theta_ = p.clone();
  }
  mu_hat_ = at::matmul(theta_, mu_).contiguous();
  apply_fixed();
  if (fixed_index_.defined() && options_.simplex != SimplexMethod::softmax) {
    param_.detach().index_copy_(0, fixed_index_, fixed_theta_);
  }
  return tv;
}

at::Tensor CategoricalSolver::surrogate_values() {
  switch (options_.surrogate) {
    case Surrogate::expectation:
      return mu_hat_;  // kept current by set_theta and the fused update
    case Surrogate::mode:
    case Surrogate::sample: {
      at::Tensor idx;
      if (options_.surrogate == Surrogate::mode) {
        idx = theta_.argmax(1);
      } else {
        auto gen = at::make_generator<at::CPUGeneratorImpl>(options_.seed + step_count_);
        idx = at::multinomial(theta_.clamp_min(0) + 1e-12, 1, false, gen).reshape({-1});
      }
      if (!delta_.defined()) return mu_.index_select(0, idx);
      surrogate_index_ = idx.contiguous();
      return mu_.index_select(0, idx) + delta_.gather(1, idx.reshape({-1, 1})).reshape({-1});
    }
  }
  throw std::logic_error("unhandled surrogate");
}

CategoricalStep CategoricalSolver::step() {
  const Projector& a = *problem_.projector;
  const VolumeGeometry& vol = a.volume();
  const at::Tensor mu_hat = surrogate_values().contiguous();
  const at::Tensor e = a.forward(mu_hat).reshape({-1}) - problem_.tau;
  const at::Tensor we = problem_.weights * e;
  const at::Tensor b = a.back(we).reshape({-1}).contiguous();

  CategoricalStep out;
  out.residual = (we * e).sum().item<double>();
  out.data_loss = scale_ * out.residual;
  if (delta_.defined()) {
    const at::Tensor inv_var = at::tensor(sigma_, at::kDouble).pow(-2).to(at::kFloat);
    out.offset_prior = 0.5 * options_.offsets.weight * (delta_ * delta_ * inv_var).sum().item<double>();
  }
  if (!fused_path()) {
    out.tv = general_update(mu_hat, b, out.residual);
    ++step_count_;
    return out;
  }
  const int64_t m = theta_.size(1);
  inv_norm_.resize(static_cast<size_t>(vol.voxel_count()));
  out.tv = total_variation_inverse_norms(theta_.data_ptr<float>(), vol, m, options_.tv_epsilon,
                                         inv_norm_.data());
  const bool with_tv = tv_weight_ > 0;

  FusedUpdate u;
  u.theta = theta_.data_ptr<float>();
  u.theta_next = theta_next_.data_ptr<float>();
  u.b = b.data_ptr<float>();
  u.c = c_.data_ptr<float>();
  u.mu_hat = mu_hat.data_ptr<float>();
  u.mu_hat_next = mu_hat_next_.data_ptr<float>();
  u.inv_norm = with_tv ? inv_norm_.data() : nullptr;
  u.grid = {vol.nz, vol.ny, vol.nx, m};
  u.mu = problem_.mu_per_mm.data();
  u.scale = scale_;
  u.tv_weight = tv_weight_;
  u.natural = options_.simplex == SimplexMethod::natural;
  u.optimizer.kind = options_.optimizer;
  u.optimizer.learning_rate = options_.learning_rate;
  u.optimizer.momentum = options_.momentum;
  u.moment1 = moment1_.data_ptr<float>();
  u.moment2 = moment2_.defined() ? moment2_.data_ptr<float>() : nullptr;
  u.step = ++optimizer_steps_;
  if (delta_.defined()) {
    u.delta = delta_.data_ptr<float>();
    u.delta_moment1 = delta_moment1_.data_ptr<float>();
    u.delta_moment2 = delta_moment2_.defined() ? delta_moment2_.data_ptr<float>() : nullptr;
    u.surrogate_index =
        options_.surrogate == Surrogate::expectation ? nullptr : surrogate_index_.data_ptr<int64_t>();
    u.offset_sigma = sigma_.data();
    u.offset_weight = options_.offsets.weight;
    u.offset_optimizer = u.optimizer;
    u.offset_optimizer.learning_rate = options_.offsets.learning_rate;
    u.offset_step = ++offset_steps_;
  }
  fused_categorical_update(u);
  std::swap(theta_, theta_next_);
  std::swap(mu_hat_, mu_hat_next_);
  apply_fixed();
  ++step_count_;
  return out;
}

at::Tensor CategoricalSolver::labels() const {
  const auto& vol = problem_.projector->volume();
  return theta_.argmax(1).to(at::kByte).reshape({vol.nz, vol.ny, vol.nx});
}

double CategoricalSolver::residual_of(const at::Tensor& labels) const {
  at::Tensor x = mu_.index_select(0, labels);
  if (delta_.defined()) x = x + delta_.gather(1, labels.reshape({-1, 1})).reshape({-1});
  const at::Tensor e = problem_.projector->forward(x).reshape({-1}) - problem_.tau;
  return (problem_.weights * e * e).sum().item<double>();
}

double CategoricalSolver::tv_of(const at::Tensor& labels) const {
  // The solver's own TV at the vertex, so J is its loss there.
  const VolumeGeometry& vol = problem_.projector->volume();
  const int64_t m = mu_.size(0);
  const at::Tensor one_hot = at::one_hot(labels, m).to(at::kFloat).contiguous();
  std::vector<float> inv_norm(static_cast<size_t>(vol.voxel_count()));
  return total_variation_inverse_norms(one_hot.data_ptr<float>(), vol, m, options_.tv_epsilon, inv_norm.data());
}

double CategoricalSolver::label_residual() const { return residual_of(theta_.argmax(1)); }

double CategoricalSolver::label_objective(const at::Tensor& theta) const {
  return labels_objective_at(theta, tv_weight_);
}

double CategoricalSolver::labels_objective_at(const at::Tensor& theta, double tv_weight) const {
  const at::Tensor labels = theta.argmax(1);
  return scale_ * residual_of(labels) + tv_weight * tv_of(labels);
}

bool CategoricalSolver::keep_start_if_better(CategoricalResult& out) {
  at::Tensor start = std::move(start_theta_);
  start_theta_ = at::Tensor();  // only the first run compares with the start
  if (!start.defined() || out.iterations == 0 || !out.finite) return false;
  if (fixed_index_.defined() && fixed_index_.numel() > 0) start.index_copy_(0, fixed_index_, fixed_theta_);
  const at::Tensor final_labels = theta_.argmax(1), start_labels = start.argmax(1);
  out.residual = residual_of(final_labels);
  const double start_residual = residual_of(start_labels);
  out.label_objective = scale_ * out.residual + tv_weight_ * tv_of(final_labels);
  start_.label_objective = scale_ * start_residual + tv_weight_ * tv_of(start_labels);
  if (start_.label_objective < out.label_objective) {
    set_theta(start);
    start_.kept = true;
    out.residual = start_residual;
  }
  return true;
}

namespace {

double confident_fraction(const at::Tensor& theta) {
  const at::Tensor conf = std::get<0>(theta.max(1));
  return (conf > kConfidentProbability).to(at::kFloat).mean().item<double>();
}

}  // namespace

bool CategoricalSolver::run_steps(CategoricalResult& out, const ProgressCallback& progress) {
  // The labels (and offsets) at the last check that found them changed, and
  // since which step.
  const bool watch_labels = options_.stable_label_steps > 0;
  at::Tensor checked = watch_labels ? theta_.argmax(1) : at::Tensor();
  at::Tensor checked_offsets = watch_labels && delta_.defined() ? delta_.clone() : at::Tensor();
  const at::Tensor offset_units =
      checked_offsets.defined()
          ? at::tensor(sigma_, at::kDouble).reciprocal().div(kStableOffsetFraction).to(at::kFloat).reshape({1, -1})
          : at::Tensor();
  int unchanged_since = 0;
  out.labels_stable = false;
  for (int it = 0; it < options_.iterations; ++it) {
    const CategoricalStep s = step();
    const double loss = objective(s);
    out.loss_history.push_back(loss);
    ++out.iterations;
    if (!std::isfinite(loss)) {
      out.finite = false;
      return true;
    }
    const bool last = it + 1 == options_.iterations;
    if (watch_labels && !last && (it + 1) % kStableLabelCheckSteps == 0) {
      at::Tensor now = theta_.argmax(1);
      const bool offsets_moved =
          checked_offsets.defined() && ((delta_ - checked_offsets).abs() * offset_units).max().item<double>() > 1.0;
      if (!now.equal(checked) || offsets_moved) {
        checked = std::move(now);
        if (checked_offsets.defined()) checked_offsets = delta_.clone();
        unchanged_since = it + 1;
      } else if (it + 1 - unchanged_since >= options_.stable_label_steps) {
        out.labels_stable = true;
        if (progress) progress(options_.iterations, options_.iterations);  // the bar ends where the run does
        return true;
      }
    }
    if (progress && !progress(it + 1, options_.iterations)) return false;
  }
  return true;
}

CategoricalResult CategoricalSolver::run(const ProgressCallback& progress) {
  CategoricalResult out;
  // tv_backoffs: the state to run again from with a weaker prior, and the
  // best run so far by J at the run's own TV weight.
  const at::Tensor rerun_theta = options_.tv_backoffs > 0 ? theta_.clone() : at::Tensor();
  const at::Tensor rerun_offsets = rerun_theta.defined() && delta_.defined() ? delta_.clone() : at::Tensor();
  const double own_tv_weight = tv_weight_;
  at::Tensor best_theta, best_offsets;
  double best_j = INFINITY, best_tv_weight = tv_weight_;
  while (run_steps(out, progress) && out.finite && out.tv_backoffs < options_.tv_backoffs &&
         confident_fraction(theta_) < kConvergedFraction) {
    const double j = labels_objective_at(theta_, own_tv_weight);
    if (j < best_j) {
      best_j = j;
      best_theta = theta_.clone();
      best_offsets = delta_.defined() ? delta_.clone() : at::Tensor();
      best_tv_weight = tv_weight_;
    }
    tv_weight_ *= options_.tv_backoff_factor;
    ++out.tv_backoffs;
    theta_ = rerun_theta.clone();
    if (rerun_offsets.defined()) delta_ = rerun_offsets.clone();
    restart_from_theta();
  }
  if (out.tv_backoffs > 0 && out.finite) {
    // The weaker prior is a way to a better vertex, not another objective:
    // its labels are kept only where they fit J at the run's own weight
    // better than those of the runs before it.
    out.backoff_objective = labels_objective_at(theta_, own_tv_weight);
    out.backoff_kept = out.backoff_objective < best_j;
    if (!out.backoff_kept) {
      theta_ = best_theta;
      if (best_offsets.defined()) delta_ = best_offsets;
      tv_weight_ = best_tv_weight;
      restart_from_theta();
    }
  }
  out.tv_weight = tv_weight_;
  tv_weight_ = own_tv_weight;  // the objective stays the run's: keep_better_start compares with it
  const bool compared = keep_start_if_better(out);  // before out.start is copied
  out.theta = theta_.clone();
  out.finite = out.finite && at::isfinite(out.theta).all().item<bool>();
  out.labels = labels();
  if (!compared) out.residual = label_residual();
  out.data_scale = scale_;
  out.start = start_;
  out.mean_confidence = std::get<0>(out.theta.max(1)).mean().item<double>();
  out.confident_fraction = confident_fraction(out.theta);
  if (delta_.defined()) {
    out.offsets = delta_.clone();
    const at::Tensor chosen = delta_.gather(1, theta_.argmax(1).reshape({-1, 1}));
    out.mean_abs_offset_per_mm = chosen.abs().mean().item<double>();
  }
  return out;
}

}  // namespace dxct::recon
