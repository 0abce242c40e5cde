// Material calibration: exact recovery from noise-free data of a known
// segmentation, several scans, a held material, and refusals.
#include "recon/calibration/material_calibration.h"

#include <cmath>
#include <stdexcept>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

namespace dxct::recon {
namespace {

struct Scene {
  std::unique_ptr<Projector> projector;
  std::vector<uint8_t> labels;
};

Scene scene(int64_t n, double shift) {
  CircularGeometry c;
  c.type = GeometryType::fan2d;
  c.cols = 3 * n / 2;
  c.source_origin_mm = 5.0 * n;
  c.origin_detector_mm = 2.0 * n;
  for (int k = 0; k < 20; ++k) c.angles_rad.push_back(2 * M_PI * k / 20);
  VolumeGeometry v;
  v.ny = v.nx = n;
  Scene s{make_projector(expand(c), v), std::vector<uint8_t>(n * n, 0)};
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double x = j - n / 2.0 + shift, y = i - n / 2.0;
      if (x * x + y * y < 0.16 * n * n) s.labels[i * n + j] = 2;
      if (std::abs(x) < 0.1 * n && std::abs(y) < 0.2 * n) s.labels[i * n + j] = 1;
    }
  return s;
}

at::Tensor project(const Scene& s, const std::vector<double>& mu) {
  std::vector<float> x(s.labels.size());
  for (size_t i = 0; i < x.size(); ++i) x[i] = static_cast<float>(mu[s.labels[i]]);
  return s.projector->forward(at::tensor(x)).reshape({-1});
}

TEST(MaterialCalibration, RecoversTheCoefficientsOfNoiseFreeData) {
  const std::vector<double> mu{0.0, 0.021, 0.034};
  const Scene a = scene(32, 0.0), b = scene(32, 3.0);
  MaterialCalibration cal(3);
  const at::Tensor tau_a = project(a, mu);
  cal.add(*a.projector, tau_a, at::ones_like(tau_a), a.labels);
  const at::Tensor tau_b = project(b, mu);
  cal.add(*b.projector, tau_b, at::ones_like(tau_b), b.labels);
  const auto fit = cal.solve({0.0, std::nullopt, std::nullopt});
  EXPECT_DOUBLE_EQ(fit.mu_per_mm[0], 0.0);
  EXPECT_NEAR(fit.mu_per_mm[1], 0.021, 1e-6);
  EXPECT_NEAR(fit.mu_per_mm[2], 0.034, 1e-6);
  EXPECT_LT(fit.relative_residual(), 1e-4);
  EXPECT_EQ(fit.rays, 2 * tau_a.numel());
  // Everything free: air comes out at 0 as well.
  const auto all = cal.solve({std::nullopt, std::nullopt, std::nullopt});
  EXPECT_NEAR(all.mu_per_mm[0], 0.0, 1e-6);
  EXPECT_NEAR(all.mu_per_mm[2], 0.034, 1e-6);
  ASSERT_EQ(cal.label_projections().size(), 2u);
}

TEST(MaterialCalibration, LeftOutRaysAndNegativeDepthsAreFine) {
  const std::vector<double> mu{0.0, 0.02, 0.05};
  const Scene a = scene(24, 1.0);
  at::Tensor tau = project(a, mu).clone();
  at::Tensor w = at::ones_like(tau);
  tau[0] = std::nanf("");
  w[0] = 0;
  tau[1] = -0.01f;  // noise below 0 in the empty beam
  MaterialCalibration cal(3);
  cal.add(*a.projector, tau, w, a.labels);
  const auto fit = cal.solve({0.0, std::nullopt, std::nullopt});
  EXPECT_TRUE(std::isfinite(fit.mu_per_mm[1]));
  EXPECT_NEAR(fit.mu_per_mm[2], 0.05, 1e-3);
}

TEST(MaterialCalibration, Refusals) {
  const Scene a = scene(16, 0.0);
  MaterialCalibration cal(4);  // label 3 never appears
  const at::Tensor tau = project(a, {0, 0.01, 0.02});
  EXPECT_THROW(cal.add(*a.projector, tau.narrow(0, 0, 5), at::ones({5}), a.labels), std::invalid_argument);
  EXPECT_THROW(cal.add(*a.projector, tau, at::ones_like(tau), std::vector<uint8_t>(3, 0)),
               std::invalid_argument);
  cal.add(*a.projector, tau, at::ones_like(tau), a.labels);
  EXPECT_THROW(cal.solve({0.0, std::nullopt, std::nullopt, std::nullopt}), std::invalid_argument);
  EXPECT_THROW(cal.solve({0.0}), std::invalid_argument);
  EXPECT_THROW(MaterialCalibration(0), std::invalid_argument);
  MaterialCalibration two(2);
  std::vector<uint8_t> bad = a.labels;
  bad[0] = 2;
  EXPECT_THROW(two.add(*a.projector, tau, at::ones_like(tau), bad), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
