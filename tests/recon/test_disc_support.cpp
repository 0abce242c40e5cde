// The disc support fit: an off-centre disc seen by fan and parallel beams,
// full and limited (30 degree) arcs, a truncated projection, a notch in the
// rim, and refusals.
#include "recon/priors/disc_support.h"

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

namespace dxct::recon {
namespace {

// Exact chord lengths through a disc (cx, cy, r) times mu for every ray.
std::vector<float> disc_sinogram(const ProjectionGeometry& g, double cx, double cy, double r, double mu) {
  std::vector<float> tau(g.projection_count() * g.cols, 0.0f);
  for (int64_t p = 0; p < g.projection_count(); ++p) {
    const auto& v = g.vectors[p];
    for (int64_t j = 0; j < g.cols; ++j) {
      const double s = j - (g.cols - 1) / 2.0;
      const double qx = v[3] + s * v[6], qy = v[4] + s * v[7];
      double ox, oy, dx, dy;
      if (is_parallel(g.type)) {
        ox = qx; oy = qy; dx = v[0]; dy = v[1];
      } else {
        ox = v[0]; oy = v[1]; dx = qx - v[0]; dy = qy - v[1];
      }
      const double len = std::hypot(dx, dy);
      dx /= len;
      dy /= len;
      // distance from the centre to the line
      const double d = std::abs((cx - ox) * dy - (cy - oy) * dx);
      if (d < r) tau[p * g.cols + j] = static_cast<float>(mu * 2 * std::sqrt(r * r - d * d));
    }
  }
  return tau;
}

ProjectionGeometry fan(double arc_deg, int views, int64_t cols = 200, double pitch = 0.5) {
  CircularGeometry c;
  c.type = GeometryType::fan2d;
  c.cols = cols;
  c.spacing_u_mm = pitch;
  c.source_origin_mm = 400;
  c.origin_detector_mm = 150;
  for (int k = 0; k < views; ++k) c.angles_rad.push_back(arc_deg * M_PI / 180 * k / (views - 1));
  return expand(c);
}

TEST(DiscSupport, FitsAnOffCentreDiscFromAFullFanScan) {
  const auto g = fan(360, 90);
  const auto fit = fit_disc_support(g, disc_sinogram(g, 3.0, -2.0, 30.0, 0.04));
  EXPECT_NEAR(fit.cx_mm, 3.0, 0.02);
  EXPECT_NEAR(fit.cy_mm, -2.0, 0.02);
  EXPECT_NEAR(fit.radius_mm, 30.0, 0.02);
  EXPECT_GT(fit.edges, 150);
}

TEST(DiscSupport, FitsFromALimitedArcAndParallelBeams) {
  const auto g = fan(30, 61);
  const auto fit = fit_disc_support(g, disc_sinogram(g, -4.0, 5.0, 32.0, 0.04));
  EXPECT_NEAR(fit.cx_mm, -4.0, 0.1);
  EXPECT_NEAR(fit.cy_mm, 5.0, 0.1);
  EXPECT_NEAR(fit.radius_mm, 32.0, 0.1);
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 160;
  c.spacing_u_mm = 0.5;
  for (int k = 0; k < 45; ++k) c.angles_rad.push_back(M_PI * k / 45);
  const auto p = expand(c);
  const auto pf = fit_disc_support(p, disc_sinogram(p, 1.0, 2.0, 25.0, 0.04));
  EXPECT_NEAR(pf.cx_mm, 1.0, 0.05);
  EXPECT_NEAR(pf.cy_mm, 2.0, 0.05);
  EXPECT_NEAR(pf.radius_mm, 25.0, 0.05);
}

TEST(DiscSupport, IgnoresTruncatedProjectionsAndOutliers) {
  const auto g = fan(360, 60);
  auto tau = disc_sinogram(g, 0.0, 0.0, 30.0, 0.04);
  for (int64_t j = 0; j < g.cols; ++j) tau[5 * g.cols + j] = 1.0f;  // reaches both ends
  for (int64_t j = 0; j < 40; ++j) tau[9 * g.cols + j] = 0.0f;      // a notch on one side
  const auto fit = fit_disc_support(g, tau);
  EXPECT_NEAR(fit.radius_mm, 30.0, 0.05);
  EXPECT_NEAR(fit.cx_mm, 0.0, 0.05);
  EXPECT_LT(fit.edges, 2 * 60 - 2);
}

TEST(DiscSupport, MaskAndRefusals) {
  VolumeGeometry v;
  v.ny = v.nx = 11;
  DiscFit d;
  d.cx_mm = 2.0;
  d.radius_mm = 3.0;
  const auto m = disc_mask(v, d, 0.0);
  // Voxel (row 5, col 7) is at (2, 0): inside; (row 5, col 1) at (-4, 0): outside.
  EXPECT_EQ(m[5 * 11 + 7], 1);
  EXPECT_EQ(m[5 * 11 + 1], 0);
  EXPECT_EQ(m[5 * 11 + 10], 1);  // (5, 0): distance 3
  EXPECT_EQ(disc_mask(v, d, -0.5)[5 * 11 + 10], 0);
  const auto g = fan(90, 10);
  EXPECT_THROW(fit_disc_support(g, std::vector<float>(g.cols, 0.0f)), std::invalid_argument);
  EXPECT_THROW(fit_disc_support(g, std::vector<float>(g.projection_count() * g.cols, 0.0f)),
               std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
