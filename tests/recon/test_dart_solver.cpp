#include "recon/solvers/dart_solver.h"

#include <cmath>
#include <memory>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/solvers/sirt_solver.h"

namespace dxct::recon {
namespace {

// A 2D parallel beam of `views` angles evenly over 180 degrees and `cols`
// detector pixels, on an n x n grid.
std::unique_ptr<CpuMatrixProjector> parallel_projector(int64_t n, int64_t cols, int views) {
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = cols;
  for (int k = 0; k < views; ++k) c.angles_rad.push_back(M_PI * k / views);
  VolumeGeometry v;
  v.ny = v.nx = n;
  return std::make_unique<CpuMatrixProjector>(expand(c), v);
}

TEST(Dart, KeepsUpWithSirtAndFixesInteriorVoxels) {
  const int64_t n = 32;
  const auto projector = parallel_projector(n, 48, 5);
  const CpuMatrixProjector& a = *projector;
  at::Tensor truth = at::zeros({n * n}, at::kLong);
  auto t = truth.accessor<int64_t, 1>();
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double x = j - 15.5, y = 15.5 - i;
      if (x * x + y * y < 150) t[i * n + j] = 2;
      if (std::abs(x) < 4 && std::abs(y - 2) < 3) t[i * n + j] = 1;
      if ((x - 6) * (x - 6) + (y + 6) * (y + 6) < 6) t[i * n + j] = 0;
    }
  const at::Tensor mu = at::tensor(std::vector<float>{0.0f, 0.02f, 0.04f});
  Problem p{&a, a.forward(mu.index_select(0, truth)).reshape({-1}), {}, {0.0, 0.02, 0.04}, at::Tensor()};
  p.weights = at::ones_like(p.tau);
  auto acc = [&](const at::Tensor& l) {
    return (l.reshape({-1}).to(at::kLong) == truth).to(at::kDouble).mean().item<double>();
  };
  const double sirt = acc(SirtSolver(p, {}).run().labels);
  DartOptions o;
  o.dart_iterations = 30;
  const auto r = reconstruct_dart(p, o);
  EXPECT_EQ(r.iterations, 30);
  EXPECT_TRUE(at::isfinite(r.mu).all().item<bool>());
  // On a scene this small SIRT is already near its best; DART must not lose
  // more than a point (on the 128^2 benchmark phantoms it gains 1-4 points).
  EXPECT_GT(acc(r.labels), sirt - 0.01);
  // Most voxels end exactly on a material value (fixed at the segmentation).
  const at::Tensor on_material = (r.mu.reshape({-1, 1}) == mu.reshape({1, 3})).any(1);
  EXPECT_GT(on_material.to(at::kDouble).mean().item<double>(), 0.5);
  DartOptions bad;
  bad.free_probability = 2;
  EXPECT_THROW(reconstruct_dart(p, bad), std::invalid_argument);
}

// One DART iteration's steps, each checked on its own: the segmentation of
// the start, which voxels are freed, that the fixed ones stay at their
// material, and that the free ones fit the data left after the fixed ones'
// projection is subtracted.
class DartStep : public ::testing::Test {
 protected:
  void SetUp() override {
    a_ = parallel_projector(kN, 36, 8);
    truth_ = at::zeros({kN * kN}, at::kLong);
    auto t = truth_.accessor<int64_t, 1>();
    for (int64_t i = 0; i < kN; ++i)
      for (int64_t j = 0; j < kN; ++j) {
        const double x = j - 11.5, y = 11.5 - i;
        if (x * x + y * y < 80) t[i * kN + j] = 2;
        if (std::abs(x) < 3 && std::abs(y) < 2) t[i * kN + j] = 1;
      }
    p_ = Problem{a_.get(), a_->forward(mu_.index_select(0, truth_)).reshape({-1}), {}, {0.0, 0.02, 0.04},
                 at::Tensor()};
    p_.weights = at::ones_like(p_.tau);
  }
  double residual(const at::Tensor& x) const {
    const at::Tensor e = a_->forward(x.reshape({-1}).contiguous()).reshape({-1}) - p_.tau;
    return (e * e).sum().item<double>();
  }

  static constexpr int64_t kN = 24;
  const at::Tensor mu_ = at::tensor(std::vector<float>{0.0f, 0.02f, 0.04f});
  std::unique_ptr<CpuMatrixProjector> a_;
  at::Tensor truth_;
  Problem p_;
};

TEST_F(DartStep, FixesTheInteriorAndFitsTheBoundaryToTheRestOfTheData) {
  SirtOptions so;
  so.iterations = 20;  // a start far from converged, with boundaries to free
  const at::Tensor start = SirtSolver(p_, so).run().mu.reshape({kN, kN});
  const at::Tensor seg = threshold_labels(start, p_.mu_per_mm).to(at::kLong).reshape({kN, kN});
  const at::Tensor s = mu_.index_select(0, seg.reshape({-1})).reshape({kN, kN});
  // Boundary: a voxel with another label in its 3x3 window (edges clipped).
  at::Tensor boundary = at::zeros({kN, kN}, at::kBool);
  auto l = seg.accessor<int64_t, 2>();
  auto b = boundary.accessor<bool, 2>();
  for (int64_t i = 0; i < kN; ++i)
    for (int64_t j = 0; j < kN; ++j)
      for (int64_t di = -1; di <= 1; ++di)
        for (int64_t dj = -1; dj <= 1; ++dj) {
          const int64_t y = i + di, x = j + dj;
          if (y >= 0 && y < kN && x >= 0 && x < kN && l[y][x] != l[i][j]) b[i][j] = true;
        }
  ASSERT_GT(boundary.sum().item<int64_t>(), 20);
  ASSERT_LT(boundary.sum().item<int64_t>(), kN * kN / 2);
  DartOptions o;
  o.sirt_start_iterations = 20;
  o.dart_iterations = 1;
  o.free_probability = 0;
  o.smoothing = 0;
  const at::Tensor x = reconstruct_dart(p_, o).mu.reshape({kN, kN});
  // Fixed voxels sit exactly at their material's mu.
  const at::Tensor interior = boundary.logical_not();
  EXPECT_TRUE(at::equal(x.masked_select(interior), s.masked_select(interior)));
  // The free ones moved, and fit the data better with the fixed ones in
  // place than the start's values did: fitted to the data with the fixed
  // voxels' projection subtracted, not to all of it (which would count the
  // fixed voxels twice and raise the residual).
  const at::Tensor before = at::where(boundary, start, s);
  EXPECT_GT((x - before).abs().max().item<double>(), 1e-4);
  EXPECT_LT(residual(x), 0.8 * residual(before));
}

// With every voxel free and no smoothing, a DART iteration is plain SIRT:
// its 5 steps continue the start's, on the same row and column sums.
TEST_F(DartStep, EveryVoxelFreeIsSirtContinued) {
  DartOptions o;
  o.sirt_start_iterations = 30;
  o.dart_iterations = 1;
  o.sirt_iterations = 5;
  o.free_probability = 1;
  o.smoothing = 0;
  const at::Tensor x = reconstruct_dart(p_, o).mu;
  SirtOptions so;
  so.iterations = 35;
  const at::Tensor sirt = SirtSolver(p_, so).run().mu;
  EXPECT_LT((x - sirt).abs().max().item<double>(), 1e-6);
  // The smoothing averages the free voxels with their 3x3 neighbourhood.
  o.smoothing = 1;
  const at::Tensor smoothed = reconstruct_dart(p_, o).mu.reshape({kN, kN});
  const at::Tensor s2 = sirt.reshape({kN, kN});
  const double mean = s2.slice(0, 10, 13).slice(1, 10, 13).mean().item<double>();
  EXPECT_NEAR(smoothed[11][11].item<double>(), mean, 1e-6);
}

}  // namespace
}  // namespace dxct::recon
