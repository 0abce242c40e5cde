#include "recon/calibration/material_calibration.h"

#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include <ATen/ATen.h>

namespace dxct::recon {

MaterialCalibration::MaterialCalibration(int material_count)
    : m_(material_count),
      normal_(static_cast<size_t>(material_count) * material_count, 0.0),
      rhs_(material_count, 0.0) {
  if (material_count < 1 || material_count > 255) {
    throw std::invalid_argument("material calibration needs 1..255 materials, found " +
                                std::to_string(material_count));
  }
}

void MaterialCalibration::add(const Projector& projector, const at::Tensor& tau_in,
                              const at::Tensor& weights_in, const std::vector<uint8_t>& labels) {
  const int64_t rays = projector.geometry().ray_count();
  const int64_t voxels = projector.volume().voxel_count();
  if (tau_in.numel() != rays || weights_in.numel() != rays) {
    throw std::invalid_argument("calibration: tau and weights need " + std::to_string(rays) +
                                " values, found " + std::to_string(tau_in.numel()) + " and " +
                                std::to_string(weights_in.numel()));
  }
  if (static_cast<int64_t>(labels.size()) != voxels) {
    throw std::invalid_argument("calibration: the segmentation has " + std::to_string(labels.size()) +
                                " voxels, the volume " + std::to_string(voxels));
  }
  const at::Tensor w = weights_in.reshape({-1}).to(at::kDouble);
  // Left-out rays may hold NaN: zero them so that they drop out of the sums.
  const at::Tensor t0 = tau_in.reshape({-1}).to(at::kDouble);
  const at::Tensor tau = at::where(w > 0, t0, at::zeros_like(t0));
  const at::Tensor l = at::from_blob(const_cast<uint8_t*>(labels.data()), {voxels}, at::kByte).to(at::kLong);
  if (l.max().item<int64_t>() >= m_) {
    throw std::invalid_argument("calibration: label " + std::to_string(l.max().item<int64_t>()) +
                                " but only " + std::to_string(m_) + " materials");
  }
  std::vector<at::Tensor> p(m_);
  for (int k = 0; k < m_; ++k) {
    const at::Tensor indicator = (l == k).to(at::kFloat);
    p[k] = indicator.any().item<bool>() ? projector.forward(indicator).reshape({-1}).to(at::kDouble)
                                        : at::zeros({rays}, at::kDouble);
  }
  for (int a = 0; a < m_; ++a) {
    rhs_[a] += (w * p[a] * tau).sum().item<double>();
    for (int b = 0; b < m_; ++b) normal_[a * m_ + b] += (w * p[a] * p[b]).sum().item<double>();
  }
  tau_norm_ += (w * tau * tau).sum().item<double>();
  rays_ += (w > 0).sum().item<int64_t>();
  projections_.push_back(at::stack(p).to(at::kFloat));
  taus_.push_back(tau.to(at::kFloat));
  weights_.push_back(w.to(at::kFloat));
}

CalibrationFit MaterialCalibration::solve(const std::vector<std::optional<double>>& fixed) const {
  if (static_cast<int>(fixed.size()) != m_) {
    throw std::invalid_argument("calibration: 'fixed' needs one entry per material");
  }
  std::vector<int> free;
  for (int k = 0; k < m_; ++k) {
    if (!fixed[k]) free.push_back(k);
  }
  const size_t n = free.size();
  // Reduced system over the free materials: M_ff mu_f = q_f - M_fx mu_x.
  std::vector<double> a(n * n), b(n);
  for (size_t i = 0; i < n; ++i) {
    const int k = free[i];
    if (!(normal_[k * m_ + k] > 0)) {
      throw std::invalid_argument("calibration: material " + std::to_string(k) +
                                  " does not appear in any calibration scan's segmentation");
    }
    b[i] = rhs_[k];
    for (int l = 0; l < m_; ++l) {
      if (fixed[l]) b[i] -= normal_[k * m_ + l] * *fixed[l];
    }
    for (size_t j = 0; j < n; ++j) a[i * n + j] = normal_[k * m_ + free[j]];
  }
  // Gaussian elimination with partial pivoting (m is tiny).
  for (size_t c = 0; c < n; ++c) {
    size_t piv = c;
    for (size_t r = c + 1; r < n; ++r) {
      if (std::abs(a[r * n + c]) > std::abs(a[piv * n + c])) piv = r;
    }
    if (!(std::abs(a[piv * n + c]) > 1e-12 * std::abs(a[c * n + c] + 1.0))) {
      throw std::invalid_argument("calibration: the normal equations are singular (two materials "
                                  "always appear together?)");
    }
    if (piv != c) {
      for (size_t k = 0; k < n; ++k) std::swap(a[c * n + k], a[piv * n + k]);
      std::swap(b[c], b[piv]);
    }
    for (size_t r = c + 1; r < n; ++r) {
      const double f = a[r * n + c] / a[c * n + c];
      for (size_t k = c; k < n; ++k) a[r * n + k] -= f * a[c * n + k];
      b[r] -= f * b[c];
    }
  }
  std::vector<double> x(n);
  for (size_t r = n; r-- > 0;) {
    double s = b[r];
    for (size_t k = r + 1; k < n; ++k) s -= a[r * n + k] * x[k];
    x[r] = s / a[r * n + r];
  }
  CalibrationFit fit;
  fit.mu_per_mm.resize(m_);
  for (int k = 0; k < m_; ++k) fit.mu_per_mm[k] = fixed[k] ? *fixed[k] : 0.0;
  for (size_t i = 0; i < n; ++i) fit.mu_per_mm[free[i]] = x[i];
  // residual = tau'Wtau - 2 mu'q + mu'M mu
  double r = tau_norm_;
  for (int k = 0; k < m_; ++k) {
    r -= 2 * fit.mu_per_mm[k] * rhs_[k];
    for (int l = 0; l < m_; ++l) r += fit.mu_per_mm[k] * normal_[k * m_ + l] * fit.mu_per_mm[l];
  }
  fit.residual = std::max(r, 0.0);
  fit.data_norm = tau_norm_;
  fit.rays = rays_;
  return fit;
}

}  // namespace dxct::recon
