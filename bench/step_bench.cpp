// Cost of one solver step on the reference scan of the foundation issue:
// 2D parallel beam, 256 x 256 voxels, 45 views over 180 degrees, 384
// detector pixels (ASTRA 2.2's single-threaded CPU SIRT with its line
// projector takes 31-35 ms per step on the 2-core dev machine). Also a 3D
// cone-beam step with the matrix-free projector.
//
//   build/bench/dxct_step_bench
#include <cmath>

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <benchmark/benchmark.h>

#include "recon/projector/matrix_rows.h"
#include "recon/projector/projector.h"
#include "recon/projector/view_rows_projector.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/categorical_update.h"
#include "recon/solvers/simplex.h"
#include "recon/solvers/total_variation.h"
#include "recon/solvers/sirt_solver.h"

namespace {

using namespace dxct::recon;

struct Scene {
  std::unique_ptr<Projector> projector;
  Problem problem;
};

// view_rows: the live pipeline's projector over rows traced per view.
Scene make_scene(bool three_d, ProjectorKind kind, bool view_rows = false) {
  CircularGeometry c;
  VolumeGeometry v;
  if (!three_d) {
    c.type = GeometryType::parallel2d;
    c.cols = 384;
    for (int k = 0; k < 45; ++k) c.angles_rad.push_back(M_PI * k / 45);
    v.ny = v.nx = 256;
  } else {
    c.type = GeometryType::cone3d;
    c.cols = c.rows = 96;
    c.source_origin_mm = 256;
    c.origin_detector_mm = 128;
    c.spacing_u_mm = c.spacing_v_mm = 1.5;
    for (int k = 0; k < 40; ++k) c.angles_rad.push_back(2 * M_PI * k / 40);
    v.nz = v.ny = v.nx = 64;
  }
  Scene s;
  ProjectorOptions o;
  o.kind = kind;
  s.projector = view_rows ? make_view_rows_projector(expand(c), v) : make_projector(expand(c), v, o);
  // A disc / cylinder of two materials in air.
  at::Tensor x = at::zeros({v.nz, v.ny, v.nx});
  const at::Tensor yy = at::linspace(-1, 1, v.ny).reshape({1, v.ny, 1});
  const at::Tensor xx = at::linspace(-1, 1, v.nx).reshape({1, 1, v.nx});
  const at::Tensor r2 = yy * yy + xx * xx;
  x = at::where(r2 < 0.64, at::full_like(x, 0.02), x);
  x = at::where(r2 < 0.16, at::full_like(x, 0.04), x);
  s.problem.projector = s.projector.get();
  s.problem.tau = s.projector->forward(x).reshape({-1});
  s.problem.weights = at::ones_like(s.problem.tau);
  s.problem.mu_per_mm = {0.0, 0.01, 0.02, 0.03, 0.04, 0.05};
  return s;
}

void BM_SirtStep2d(benchmark::State& state) {
  Scene s = make_scene(false, ProjectorKind::matrix);
  SirtSolver sirt(s.problem, {});
  for (auto _ : state) sirt.step();
  state.SetLabel(s.projector->name());
}

void BM_CategoricalStep2d(benchmark::State& state) {
  Scene s = make_scene(false, ProjectorKind::matrix);
  CategoricalOptions o;
  o.init = InitKind::uniform;
  CategoricalSolver solver(s.problem, o);
  for (auto _ : state) solver.step();
  state.SetLabel(s.projector->name());
}

// The same step with per-voxel offsets (docs/offsets.md) switched on.
void BM_CategoricalStep2dOffsets(benchmark::State& state) {
  Scene s = make_scene(false, ProjectorKind::matrix);
  CategoricalOptions o;
  o.init = InitKind::uniform;
  o.offsets.enabled = true;
  CategoricalSolver solver(s.problem, o);
  for (auto _ : state) solver.step();
  state.SetLabel(s.projector->name());
}

void BM_CategoricalStep2dViewRows(benchmark::State& state) {
  Scene s = make_scene(false, ProjectorKind::matrix, true);
  CategoricalOptions o;
  o.init = InitKind::uniform;
  CategoricalSolver solver(s.problem, o);
  for (auto _ : state) solver.step();
  state.SetLabel(s.projector->name());
}

void BM_ForwardBack2dRay(benchmark::State& state) {
  Scene s = make_scene(false, ProjectorKind::ray);
  const at::Tensor x = at::rand({256 * 256});
  for (auto _ : state) benchmark::DoNotOptimize(s.projector->back(s.projector->forward(x)));
  state.SetLabel(s.projector->name());
}

void BM_SirtStep3dCone(benchmark::State& state) {
  Scene s = make_scene(true, ProjectorKind::ray);
  SirtSolver sirt(s.problem, {});
  for (auto _ : state) sirt.step();
  state.SetLabel(s.projector->name());
}

void BM_CategoricalStep3dCone(benchmark::State& state) {
  Scene s = make_scene(true, ProjectorKind::ray);
  CategoricalOptions o;
  o.init = InitKind::uniform;
  CategoricalSolver solver(s.problem, o);
  for (auto _ : state) solver.step();
  state.SetLabel(s.projector->name());
}

// The categorical step's own work without the projections: the TV norms and
// the fused update (categorical_update.h) on the reference scan's grid, 6
// materials, Theta part-way to convergence (random, sharpened).
void BM_CategoricalUpdate2d(benchmark::State& state) {
  const int64_t n = 256 * 256, m = 6;
  VolumeGeometry vol;
  vol.ny = vol.nx = 256;
  at::manual_seed(3);
  at::Tensor theta = at::softmax(at::randn({n, m}) * 4, 1).contiguous();
  project_rows_to_simplex_(theta);
  at::Tensor theta_next = at::empty_like(theta), moment1 = at::zeros_like(theta), moment2 = at::zeros_like(theta);
  const at::Tensor b = at::randn({n}) * 1e-2, c = at::rand({n}) * 1e-2 + 1e-3;
  const std::vector<double> mu = {0.0, 0.01, 0.02, 0.03, 0.04, 0.05};
  const at::Tensor mu_hat = at::matmul(theta, at::tensor(mu, at::kDouble).to(at::kFloat)).contiguous();
  at::Tensor mu_hat_next = at::empty_like(mu_hat);
  std::vector<float> inv_norm(static_cast<size_t>(n));
  FusedUpdate u;
  u.theta = theta.data_ptr<float>();
  u.theta_next = theta_next.data_ptr<float>();
  u.b = b.data_ptr<float>();
  u.c = c.data_ptr<float>();
  u.mu_hat = mu_hat.data_ptr<float>();
  u.mu_hat_next = mu_hat_next.data_ptr<float>();
  u.inv_norm = inv_norm.data();
  u.grid = {1, 256, 256, m};
  u.mu = mu.data();
  u.scale = 1.0;
  u.tv_weight = 1e-3;
  u.moment1 = moment1.data_ptr<float>();
  u.moment2 = moment2.data_ptr<float>();
  for (auto _ : state) {
    benchmark::DoNotOptimize(total_variation_inverse_norms(u.theta, vol, m, 1e-4, inv_norm.data()));
    fused_categorical_update(u);
    ++u.step;
  }
}

// Building the cached matrix of the reference scan (what a live round
// would pay if it rebuilt the matrix of all views so far).
void BM_MatrixBuild2d(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(make_scene(false, ProjectorKind::matrix));
}

// One view's matrix rows as the live pipeline traces them for a binned
// detector (dxct_ingest_bench --pipeline: 1024^2 frames of 0.2 mm pixels
// binned 8 x 8, each binned pixel 4 x 4 sub-rays, 64^3 voxels of 1 mm).
void BM_ViewRowsSubrays3d(benchmark::State& state) {
  CircularGeometry c;
  c.type = GeometryType::cone3d;
  c.cols = c.rows = 128;
  c.spacing_u_mm = c.spacing_v_mm = 1.6;
  c.source_origin_mm = 500;
  c.origin_detector_mm = 300;
  c.angles_rad = {0.3};
  ProjectionGeometry g = expand(c);
  g.subrays = 4;
  VolumeGeometry v;
  v.nz = v.ny = v.nx = 64;
  for (auto _ : state) benchmark::DoNotOptimize(trace_matrix_rows(g, v));
}

BENCHMARK(BM_MatrixBuild2d)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ViewRowsSubrays3d)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SirtStep2d)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_CategoricalStep2d)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_CategoricalUpdate2d)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_CategoricalStep2dOffsets)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_CategoricalStep2dViewRows)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_ForwardBack2dRay)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SirtStep3dCone)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_CategoricalStep3dCone)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
