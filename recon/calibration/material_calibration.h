// Material calibration: the attenuation of each material from scans whose
// segmentation is known (HTC2022: the official segmentations of the
// full-angle training scans). Least squares over the per-label mu:
//
//   min_mu  sum_scans sum_r w_r ( sum_k mu_k (A 1_k)_r - tau_r )^2
//
// with 1_k the indicator volume of label k. The normal equations are m x m:
//   M_kl = sum_r w_r (A 1_k)_r (A 1_l)_r,   q_k = sum_r w_r (A 1_k)_r tau_r,
// accumulated scan by scan (m forward projections per scan). Materials may
// be held fixed (air at 0 by default in dxct calibrate). Units: mu in 1/mm,
// tau dimensionless, A in mm. Tests: tests/recon/test_material_calibration.cpp.
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include <ATen/Tensor.h>

#include "recon/projector/projector.h"

namespace dxct::recon {

struct CalibrationFit {
  std::vector<double> mu_per_mm;  // label order
  double residual = 0.0;          // sum_r w_r e_r^2 at the fitted mu
  double data_norm = 0.0;         // sum_r w_r tau_r^2
  int64_t rays = 0;               // rays with w_r > 0
  double relative_residual() const { return data_norm > 0 ? std::sqrt(residual / data_norm) : 0.0; }
};

class MaterialCalibration {
 public:
  explicit MaterialCalibration(int material_count);

  // One scan: tau and weights [rays], labels [voxels] (values < m). The
  // label projections A 1_k are kept ([m, rays] float32) so that the linear
  // model sum_k mu_k (A 1_k) can be formed after solve() (the target of the
  // beam-hardening fit).
  void add(const Projector& projector, const at::Tensor& tau, const at::Tensor& weights,
           const std::vector<uint8_t>& labels);

  // Solves with fixed[k] set for the materials held at a given value.
  // Throws std::invalid_argument when a free material never appears in the
  // scans (its column is 0) or the system is singular.
  CalibrationFit solve(const std::vector<std::optional<double>>& fixed) const;

  // The label projections of scan s ([m, rays]), and its tau/weights.
  const std::vector<at::Tensor>& label_projections() const { return projections_; }
  const std::vector<at::Tensor>& taus() const { return taus_; }
  const std::vector<at::Tensor>& weights() const { return weights_; }

 private:
  int m_;
  std::vector<double> normal_;  // [m][m]
  std::vector<double> rhs_;     // [m]
  double tau_norm_ = 0.0;
  int64_t rays_ = 0;
  std::vector<at::Tensor> projections_, taus_, weights_;
};

}  // namespace dxct::recon
