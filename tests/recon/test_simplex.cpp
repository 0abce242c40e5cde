#include "recon/solvers/simplex.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>

namespace dxct::recon {
namespace {

TEST(Simplex, ProjectsOntoTheSimplex) {
  at::manual_seed(1);
  at::Tensor t = at::randn({1000, 5}, at::kDouble) * 3;
  project_rows_to_simplex_(t);
  EXPECT_LT((t.sum(1) - 1).abs().max().item<double>(), 1e-12);
  EXPECT_GE(t.min().item<double>(), 0.0);
}

TEST(Simplex, KnownProjectionsAndFixedPoints) {
  at::Tensor t = at::tensor(std::vector<double>{0.2, 0.3, 0.5, 2.0, 0.0, 0.0, 0.5, 0.5, 0.5}).reshape({3, 3});
  project_rows_to_simplex_(t);
  // A point on the simplex stays; (2, 0, 0) goes to the vertex; (.5,.5,.5) to the centre.
  EXPECT_NEAR(t[0][1].item<double>(), 0.3, 1e-15);
  EXPECT_NEAR(t[1][0].item<double>(), 1.0, 1e-15);
  EXPECT_NEAR(t[2][2].item<double>(), 1.0 / 3, 1e-15);
}

TEST(Simplex, IsTheEuclideanNearestPoint) {
  // Against a brute-force search over a fine grid of the 2-simplex.
  const std::vector<double> y = {0.9, -0.4, 0.3};
  at::Tensor t = at::tensor(y).reshape({1, 3});
  project_rows_to_simplex_(t);
  double best = 1e9;
  for (int a = 0; a <= 400; ++a)
    for (int b = 0; a + b <= 400; ++b) {
      const double p0 = a / 400.0, p1 = b / 400.0, p2 = 1 - p0 - p1;
      best = std::min(best, (p0 - y[0]) * (p0 - y[0]) + (p1 - y[1]) * (p1 - y[1]) + (p2 - y[2]) * (p2 - y[2]));
    }
  const double got = (t.reshape({-1}) - at::tensor(y)).pow(2).sum().item<double>();
  EXPECT_LE(got, best + 1e-12);
}

TEST(Simplex, NonFiniteRowsBecomeUniform) {
  at::Tensor t = at::tensor(std::vector<float>{NAN, 1.0f, INFINITY, 0.0f}).reshape({2, 2});
  project_rows_to_simplex_(t);
  EXPECT_FLOAT_EQ(t[0][0].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(t[1][1].item<float>(), 0.5f);
}

}  // namespace
}  // namespace dxct::recon
