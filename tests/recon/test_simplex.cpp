#include "recon/solvers/simplex.h"

#include <algorithm>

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

// The fused update's batch projection (sorting network, vectorized across
// rows) against Michelot's iteration row by row, on random rows of three
// scales (float running sums: the tolerance grows with the scale), rows with ties, rows of equal entries and a row with a NaN (its
// block falls back to the row version); 600 rows cross several blocks.
template <int M>
void expect_batch_matches_michelot() {
  at::manual_seed(M);
  const int64_t rows = 600;
  at::Tensor values = at::randn({rows, M});
  const std::vector<float> scales = {0.01f, 1.0f, 30.0f};
  for (int64_t r = 0; r < rows; ++r) {
    values[r] *= scales[r % 3];
    if (r % 5 == 0) values[r][M - 1] = values[r][0].item<float>();  // a tie
    if (r % 7 == 0) values[r].fill_(0.25f);                          // all equal
  }
  values[130][1] = NAN;
  std::vector<float> batch(values.data_ptr<float>(), values.data_ptr<float>() + rows * M);
  std::vector<float> michelot = batch;
  project_rows_to_simplex_batch<float, M>(batch.data(), rows);
  for (int64_t r = 0; r < rows; ++r) project_row_to_simplex<float, 0>(michelot.data() + r * M, M);
  for (int64_t r = 0; r < rows; ++r) {
    double sum = 0.0;
    for (int k = 0; k < M; ++k) {
      const float got = batch[r * M + k];
      // Float running sums: the error grows with the entries' scale.
      const double tolerance = 1e-6 * std::max(1.0f, scales[r % 3]);
      EXPECT_NEAR(got, michelot[r * M + k], tolerance) << "M " << M << " row " << r << " entry " << k;
      EXPECT_GE(got, 0.0f);
      sum += got;
    }
    EXPECT_NEAR(sum, 1.0, 1e-5) << "M " << M << " row " << r;
  }
  EXPECT_FLOAT_EQ(batch[130 * M + 1], 1.0f / M);  // the NaN row became uniform
}

TEST(Simplex, BatchSortingNetworkMatchesMichelotForEveryFixedLength) {
  expect_batch_matches_michelot<2>();
  expect_batch_matches_michelot<3>();
  expect_batch_matches_michelot<4>();
  expect_batch_matches_michelot<5>();
  expect_batch_matches_michelot<6>();
  expect_batch_matches_michelot<7>();
  expect_batch_matches_michelot<8>();
}

TEST(Simplex, NonFiniteRowsBecomeUniform) {
  at::Tensor t = at::tensor(std::vector<float>{NAN, 1.0f, INFINITY, 0.0f}).reshape({2, 2});
  project_rows_to_simplex_(t);
  EXPECT_FLOAT_EQ(t[0][0].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(t[1][1].item<float>(), 0.5f);
}

}  // namespace
}  // namespace dxct::recon
