// The grid-refinement test scene: a disc with two thin rings and an insert,
// rendered on a grid twice as fine as the scan's, so that its boundaries cut
// the scan grid's voxels; one parallel-beam sinogram, noise-free, as a
// Problem on the scan's grid and on the 2x grid.
#pragma once

#include <cmath>
#include <memory>
#include <utility>
#include <vector>

#include <ATen/ATen.h>

#include "recon/geometry/label_grid.h"
#include "recon/projector/cpu_ray_projector.h"
#include "recon/solvers/problem.h"
#include "tests/recon/disc_scene.h"

namespace dxct::recon::test_scenes {

struct FineScene {
  std::unique_ptr<Projector> coarse_projector, fine_projector;
  Problem coarse, fine;
  at::Tensor truth;  // the fine phantom's block majority on the scan grid [n * n]
};

inline FineScene fine_scene(int64_t n, int views) {
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 3 * n / 2;
  c.angles_rad = golden_angles(views);
  const VolumeGeometry v = volume_of(1, n, n), f = refined_volume(v, 2);
  FineScene s;
  s.coarse_projector = std::make_unique<CpuRayProjector>(expand(c), v);
  s.fine_projector = std::make_unique<CpuRayProjector>(expand(c), f);
  std::vector<uint8_t> phantom(f.voxel_count(), 0);
  for (int64_t i = 0; i < f.ny; ++i)
    for (int64_t j = 0; j < f.nx; ++j) {
      const double x = (j - (f.nx - 1) / 2.0) * f.vx_mm, y = ((f.ny - 1) / 2.0 - i) * f.vy_mm;
      const double r = std::hypot(x, y) / n;
      uint8_t m = 0;
      if (r < 0.42) m = 2;
      if (r < 0.33) m = 1;
      if (r < 0.27) m = 3;
      if (std::abs(x - 0.07 * n) < 0.09 * n && std::abs(y + 0.03 * n) < 0.06 * n) m = 1;
      phantom[i * f.nx + j] = m;
    }
  const std::vector<double> mu = {0.0, 0.01, 0.02, 0.03};
  const at::Tensor fine_labels = at::tensor(at::ArrayRef<uint8_t>(phantom), at::kByte).to(at::kLong);
  const at::Tensor mu_t = at::tensor(std::vector<float>(mu.begin(), mu.end()));
  const at::Tensor tau = s.fine_projector->forward(mu_t.index_select(0, fine_labels)).reshape({-1});
  s.truth = at::tensor(at::ArrayRef<uint8_t>(downsample_labels(phantom, 1, f.ny, f.nx, 2)), at::kByte)
                .to(at::kLong);
  for (auto [problem, projector] : {std::pair{&s.coarse, s.coarse_projector.get()},
                                    std::pair{&s.fine, s.fine_projector.get()}}) {
    problem->projector = projector;
    problem->tau = tau;
    problem->weights = at::ones_like(tau);
    problem->mu_per_mm = mu;
    *problem = prepared(*problem);
  }
  return s;
}

}  // namespace dxct::recon::test_scenes
