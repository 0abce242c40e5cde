#include "recon/solvers/problem.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <string>
#include <stdexcept>

#include <ATen/ATen.h>

#include "recon/geometry/material_labels.h"

namespace dxct::recon {

namespace {

// 1e+20, 10000, 0.04: a value as a message shows it.
std::string number(double value) {
  std::ostringstream out;
  out << value;
  return out.str();
}

}  // namespace

void validate_problem(const Problem& p) {
  if (p.projector == nullptr) throw std::invalid_argument("problem has no projector");
  const int64_t rays = p.projector->geometry().ray_count();
  if (!p.tau.defined() || p.tau.numel() != rays) {
    throw std::invalid_argument("data has " +
                                std::to_string(p.tau.defined() ? p.tau.numel() : 0) +
                                " values but the geometry has " +
                                std::to_string(rays) + " rays");
  }
  if (!p.weights.defined() || p.weights.numel() != rays) {
    throw std::invalid_argument("weights must have one value per ray");
  }
  if (p.mu_per_mm.size() < 2) {
    throw std::invalid_argument("a discrete reconstruction needs at least two materials");
  }
  for (size_t a = 0; a < p.mu_per_mm.size(); ++a) {
    for (size_t b = 0; b < a; ++b) {
      if (static_cast<float>(p.mu_per_mm[a]) == static_cast<float>(p.mu_per_mm[b])) {
        throw std::invalid_argument("materials " + std::to_string(b) + " and " + std::to_string(a) +
                                    " share mu_per_mm " + number(p.mu_per_mm[a]) +
                                    " (in single precision); every material needs a distinct coefficient");
      }
    }
  }
  const at::Tensor used = p.weights.reshape({-1}) > 0;
  // The data of the rays in the loss (left-out rays may hold anything).
  const at::Tensor used_tau = at::where(used, p.tau.reshape({-1}), at::zeros({}, p.tau.options()));
  if (!at::isfinite(used_tau).all().item<bool>()) {
    throw std::invalid_argument("data has non-finite values with non-zero weight");
  }
  if ((p.weights < 0).any().item<bool>() || !at::isfinite(p.weights).all().item<bool>()) {
    throw std::invalid_argument("weights must be finite and non-negative");
  }
  // No detector measures an optical depth near kMaxOpticalDepth (e^-30 is
  // already below any count), and beyond it float32 sums of squared
  // residuals overflow: such a value is a unit or data-kind mistake, which
  // would otherwise surface as a solver "diverging".
  const double tau_max = used_tau.numel() > 0 ? used_tau.abs().max().item<double>() : 0.0;
  if (tau_max > kMaxOpticalDepth) {
    throw std::invalid_argument("the data holds an optical depth of " + number(tau_max) +
                                ", far beyond any measurement (at most " + number(kMaxOpticalDepth) +
                                " is accepted); check data.kind (\"log\" for optical depths, \"intensity\" "
                                "for counts) and the file's pixel values");
  }
  const VolumeGeometry& v = p.projector->volume();
  const double diagonal = std::sqrt(std::pow(v.nx * v.vx_mm, 2) + std::pow(v.ny * v.vy_mm, 2) +
                                    std::pow(v.nz * v.vz_mm, 2));
  double mu_max = 0.0;
  for (double mu : p.mu_per_mm) mu_max = std::max(mu_max, std::abs(mu));
  if (!(mu_max * diagonal <= kMaxOpticalDepth)) {
    throw std::invalid_argument("mu_per_mm " + number(mu_max) + " across the volume's diagonal of " +
                                number(diagonal) + " mm is an optical depth of " +
                                number(mu_max * diagonal) + " (at most " +
                                number(kMaxOpticalDepth) +
                                " is accepted); check that mu_per_mm is in 1/mm and voxel_mm in mm");
  }
  if (p.squared_backprojection.defined() &&
      p.squared_backprojection.numel() != p.projector->volume().voxel_count()) {
    throw std::invalid_argument("the squared back projection must have one value per voxel");
  }
}

Problem prepared(const Problem& problem) {
  validate_problem(problem);
  Problem p = problem;
  p.weights = problem.weights.reshape({-1}).to(at::kFloat).contiguous();
  const at::Tensor tau = problem.tau.reshape({-1}).to(at::kFloat);
  p.tau = at::where(p.weights > 0, tau, at::zeros_like(tau)).contiguous();
  if (p.squared_backprojection.defined()) {
    p.squared_backprojection = p.squared_backprojection.reshape({-1}).to(at::kFloat).contiguous();
  }
  return p;
}

Problem on_projector(const Problem& problem, const Projector& projector) {
  Problem p = problem;
  p.projector = &projector;
  p.squared_backprojection = at::Tensor();
  return p;
}

std::pair<double, double> mu_range(const std::vector<double>& mu) {
  const auto [lo, hi] = std::minmax_element(mu.begin(), mu.end());
  return {*lo, *hi};
}

double labels_residual(const Problem& problem, const at::Tensor& labels) {
  const std::vector<float> mu(problem.mu_per_mm.begin(), problem.mu_per_mm.end());
  const at::Tensor x = at::tensor(mu).index_select(0, labels.reshape({-1}).to(at::kLong));
  const at::Tensor e = problem.projector->forward(x).reshape({-1}) - problem.tau;
  return (problem.weights * e * e).sum().item<double>();
}

at::Tensor threshold_labels(const at::Tensor& mu_volume,
                            const std::vector<double>& mu) {
  const at::Tensor x = mu_volume.to(at::kDouble).contiguous();
  at::Tensor labels = at::empty(x.sizes(), at::TensorOptions().dtype(at::kByte));
  labels_at_midpoints(x.data_ptr<double>(), static_cast<size_t>(x.numel()), mu, labels.data_ptr<uint8_t>());
  return labels;
}

}  // namespace dxct::recon
