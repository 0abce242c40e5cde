// The small test scene shared by the solver tests: a disc of material 2 with
// a rectangular insert of material 1 in air (n x n voxels), seen by a
// parallel beam with 1.5 n detector pixels, noise-free.
#pragma once

#include <cmath>
#include <memory>
#include <vector>

#include <ATen/ATen.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/projector/cpu_ray_projector.h"
#include "recon/solvers/problem.h"

namespace dxct::recon::test_scenes {

struct DiscScene {
  std::unique_ptr<Projector> projector;
  Problem problem;
  at::Tensor truth;  // [n * n] int64 labels
};

inline std::vector<double> golden_angles(int n) {
  std::vector<double> a;
  for (int k = 0; k < n; ++k) a.push_back(std::fmod(k * 0.6180339887498949, 1.0) * 2 * M_PI);
  return a;
}

inline std::vector<double> arc_angles(int n, double degrees) {
  std::vector<double> a;
  for (int k = 0; k < n; ++k) a.push_back(degrees * M_PI / 180.0 * k / n);
  return a;
}

inline DiscScene make_disc_scene(std::vector<double> angles_rad, int64_t n,
                                 std::vector<double> mu = {0.0, 0.02, 0.04},
                                 bool cached_matrix = false) {
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 3 * n / 2;
  c.angles_rad = std::move(angles_rad);
  VolumeGeometry v;
  v.ny = v.nx = n;
  DiscScene s;
  if (cached_matrix) {
    s.projector = std::make_unique<CpuMatrixProjector>(expand(c), v);
  } else {
    s.projector = std::make_unique<CpuRayProjector>(expand(c), v);
  }
  s.truth = at::zeros({n * n}, at::kLong);
  auto t = s.truth.accessor<int64_t, 1>();
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double x = j - (n - 1) / 2.0, y = (n - 1) / 2.0 - i;
      if (x * x + y * y < 0.15 * n * n) t[i * n + j] = 2;
      if (std::abs(x + 1) < 0.15 * n && std::abs(y) < 0.12 * n) t[i * n + j] = 1;
    }
  std::vector<float> mf(mu.begin(), mu.end());
  s.problem.projector = s.projector.get();
  s.problem.tau = s.projector->forward(at::tensor(mf).index_select(0, s.truth)).reshape({-1});
  s.problem.weights = at::ones_like(s.problem.tau);
  s.problem.mu_per_mm = mu;
  return s;
}

// A grid of nz x ny x nx voxels of 1 mm.
inline VolumeGeometry volume_of(int64_t nz, int64_t ny, int64_t nx) {
  VolumeGeometry v;
  v.nz = nz;
  v.ny = ny;
  v.nx = nx;
  return v;
}

inline double accuracy(const at::Tensor& labels, const at::Tensor& truth) {
  return (labels.reshape({-1}).to(at::kLong) == truth).to(at::kDouble).mean().item<double>();
}

}  // namespace dxct::recon::test_scenes
