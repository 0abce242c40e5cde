// Projector tests: analytic chord lengths, naive per-voxel reference, exact
// adjoint pair, squared-length back projection, misses and grazing rays.
#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/projector/cpu_ray_projector.h"
#include "recon/projector/kernel_geometry.h"
#include "recon/projector/pixel_row.h"
#include "recon/projector/view_rows_projector.h"
#include "recon/projector/projector.h"

namespace dxct::recon {
namespace {

constexpr double kPi = 3.14159265358979323846;

VolumeGeometry volume2d(int64_t ny, int64_t nx, double v = 1.0) {
  VolumeGeometry vol;
  vol.ny = ny;
  vol.nx = nx;
  vol.vx_mm = vol.vy_mm = vol.vz_mm = v;
  return vol;
}

VolumeGeometry volume3d(int64_t nz, int64_t ny, int64_t nx, double v = 1.0) {
  VolumeGeometry vol = volume2d(ny, nx, v);
  vol.nz = nz;
  return vol;
}

ProjectionGeometry circular(GeometryType type, int n_angles, int64_t cols,
                            int64_t rows = 1, double du = 1.0,
                            double arc = 2 * kPi) {
  CircularGeometry c;
  c.type = type;
  c.cols = cols;
  c.rows = rows;
  c.spacing_u_mm = du;
  c.spacing_v_mm = du;
  c.source_origin_mm = 60.0;
  c.origin_detector_mm = 40.0;
  for (int k = 0; k < n_angles; ++k) c.angles_rad.push_back(0.3 + arc * k / n_angles);
  return expand(c);
}

// All four geometry types, with volumes that fit them.
struct Case {
  const char* name;
  ProjectionGeometry geometry;
  VolumeGeometry volume;
};

std::vector<Case> all_cases() {
  return {
      {"parallel2d", circular(GeometryType::parallel2d, 7, 23), volume2d(13, 17, 0.9)},
      {"fan2d", circular(GeometryType::fan2d, 6, 31), volume2d(16, 12, 1.1)},
      {"parallel3d", circular(GeometryType::parallel3d, 5, 15, 9), volume3d(7, 9, 11)},
      {"cone3d", circular(GeometryType::cone3d, 5, 19, 13), volume3d(8, 10, 9, 1.2)},
  };
}

std::vector<std::unique_ptr<Projector>> projectors_for(const Case& c) {
  std::vector<std::unique_ptr<Projector>> out;
  out.push_back(std::make_unique<CpuRayProjector>(c.geometry, c.volume));
  out.push_back(std::make_unique<CpuMatrixProjector>(c.geometry, c.volume));
  out.push_back(make_view_rows_projector(c.geometry, c.volume));
  if (cuda_projector_available() && c.geometry.subrays == 1) {  // one ray per pixel
    ProjectorOptions o;
    o.kind = ProjectorKind::cuda;
    out.push_back(make_projector(c.geometry, c.volume, o));
  }
  return out;
}

at::TensorOptions opts_for(const Projector& p, at::ScalarType t) {
  auto o = at::TensorOptions().dtype(t);
  return p.name() == "cuda-ray" ? o.device(at::kCUDA) : o;
}

// The cached matrix stores lengths in float32 (relative error ~6e-8).
double length_tolerance(const Projector& p) {
  return p.name() == "cpu-matrix" || p.name() == "cpu-view-rows" ? 1e-6 : 1e-9;
}

// Intersection length of a ray with one axis-aligned box, by the slab method.
double box_chord(const kernel::Ray& r, const double lo[3], const double hi[3]) {
  double t0 = r.t_min, t1 = r.t_max;
  for (int a = 0; a < 3; ++a) {
    if (r.d[a] == 0.0) {
      if (r.o[a] < lo[a] || r.o[a] >= hi[a]) return 0.0;
      continue;
    }
    double ta = (lo[a] - r.o[a]) / r.d[a], tb = (hi[a] - r.o[a]) / r.d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t1 > t0 ? t1 - t0 : 0.0;
}

// Naive dense system matrix: every ray against every voxel box. With
// g.subrays > 1 a pixel's entry is the mean over its sub-rays, the rays
// through the centres of its subrays x subrays (2D: subrays) equal parts.
std::vector<double> naive_matrix(const ProjectionGeometry& g, const VolumeGeometry& v) {
  const auto grid = grid_desc(v);
  const auto projs = projection_descs(g);
  const int64_t n = v.voxel_count();
  const int su = g.subrays, sv = is_2d(g.type) ? 1 : g.subrays;
  std::vector<double> a(static_cast<size_t>(g.ray_count() * n), 0.0);
  int64_t r = 0;
  for (size_t p = 0; p < projs.size(); ++p) {
    for (int64_t row = 0; row < g.rows; ++row) {
      for (int64_t col = 0; col < g.cols; ++col, ++r) {
        for (int t = 0; t < sv; ++t) {
          for (int s = 0; s < su; ++s) {
            const double du = (s + 0.5) / su - 0.5, dv = (t + 0.5) / sv - 0.5;
            const auto ray = kernel::make_ray_through(projs[p], is_parallel(g.type),
                                                      col - 0.5 * (g.cols - 1) + du, row - 0.5 * (g.rows - 1) + dv);
            for (int64_t k = 0; k < v.nz; ++k)
              for (int64_t i = 0; i < v.ny; ++i)
                for (int64_t j = 0; j < v.nx; ++j) {
                  const int64_t iy = v.ny - 1 - i;
                  double lo[3] = {grid.lo[0] + j * grid.v[0], grid.lo[1] + iy * grid.v[1],
                                  grid.lo[2] + k * grid.v[2]};
                  double hi[3] = {lo[0] + grid.v[0], lo[1] + grid.v[1], lo[2] + grid.v[2]};
                  a[r * n + (k * v.ny + i) * v.nx + j] += box_chord(ray, lo, hi) / (su * sv);
                }
          }
        }
      }
    }
  }
  return a;
}

TEST(Projector, ParallelChordsThroughBoxOfOnes) {
  // Vertical rays (angle 0: ray = (0, -1)) through a 10 x 8 box of 0.5 mm
  // voxels: every ray over the box crosses 10 * 0.5 mm.
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 8;
  c.spacing_u_mm = 0.5;
  c.angles_rad = {0.0, kPi / 2};
  const auto g = expand(c);
  const auto v = volume2d(10, 8, 0.5);
  for (auto& p : projectors_for({"box", g, v})) {
    auto y = p->forward(at::ones({10, 8}, opts_for(*p, at::kDouble))).cpu();
    for (int j = 0; j < 8; ++j) EXPECT_NEAR(y[0][0][j].item<double>(), 5.0, 1e-12) << p->name();
    // Horizontal rays: the box is 8 * 0.5 = 4 mm wide; detector pixels at
    // offsets +-0.25, +-0.75, ... all fall inside the 5 mm tall box.
    for (int j = 0; j < 8; ++j) EXPECT_NEAR(y[1][0][j].item<double>(), 4.0, 1e-12) << p->name();
  }
}

TEST(Projector, ObliqueChordsMatchSlabFormula) {
  const auto g = circular(GeometryType::parallel2d, 9, 41, 1, 0.7);
  const auto v = volume2d(20, 30, 0.6);
  const auto grid = grid_desc(v);
  const auto projs = projection_descs(g);
  double hi[3] = {-grid.lo[0], -grid.lo[1], -grid.lo[2]};
  for (auto& p : projectors_for({"oblique", g, v})) {
    auto y = p->forward(at::ones({20, 30}, opts_for(*p, at::kDouble))).cpu();
    for (int a = 0; a < g.projection_count(); ++a) {
      for (int j = 0; j < g.cols; ++j) {
        const auto ray = kernel::make_ray(projs[a], true, 0, j, 1, g.cols);
        EXPECT_NEAR(y[a][0][j].item<double>(), box_chord(ray, grid.lo, hi), length_tolerance(*p))
            << p->name() << " angle " << a << " col " << j;
      }
    }
  }
}

TEST(Projector, DiskChordsApproachAnalyticLength) {
  // A disk of radius R rasterized on a fine grid: chords through its centre
  // region match 2 sqrt(R^2 - s^2) within about a voxel.
  const int64_t n = 200;
  const double vx = 0.05, radius = 4.0;
  auto img = at::zeros({n, n}, at::kDouble);
  auto acc = img.accessor<double, 2>();
  for (int64_t i = 0; i < n; ++i)
    for (int64_t j = 0; j < n; ++j) {
      const double x = (j - (n - 1) / 2.0) * vx, y = ((n - 1) / 2.0 - i) * vx;
      acc[i][j] = x * x + y * y <= radius * radius ? 1.0 : 0.0;
    }
  const auto g = circular(GeometryType::parallel2d, 5, 61, 1, 0.12);
  for (auto& p : projectors_for({"disk", g, volume2d(n, n, vx)})) {
    auto y = p->forward(img.to(opts_for(*p, at::kDouble).device())).cpu();
    for (int a = 0; a < 5; ++a)
      for (int j = 0; j < 61; ++j) {
        const double s = (j - 30) * 0.12;
        const double expected = std::abs(s) < radius ? 2 * std::sqrt(radius * radius - s * s) : 0.0;
        EXPECT_NEAR(y[a][0][j].item<double>(), expected, 3 * vx) << "s = " << s;
      }
  }
}

// Forward, back and squared back projection against the naive dense matrix.
void expect_naive_reference(const Case& c) {
  {
    const auto a = naive_matrix(c.geometry, c.volume);
    const int64_t n = c.volume.voxel_count(), m = c.geometry.ray_count();
    auto x = at::rand({n}, at::kDouble);
    auto w = at::rand({m}, at::kDouble);
    auto xa = x.accessor<double, 1>();
    auto wa = w.accessor<double, 1>();
    std::vector<double> y_ref(m, 0.0), b_ref(n, 0.0), c_ref(n, 0.0);
    for (int64_t r = 0; r < m; ++r)
      for (int64_t i = 0; i < n; ++i) {
        const double len = a[r * n + i];
        y_ref[r] += len * xa[i];
        b_ref[i] += len * wa[r];
        c_ref[i] += len * len * wa[r];
      }
    for (auto& p : projectors_for(c)) {
      const auto o = opts_for(*p, at::kDouble);
      auto y = p->forward(x.to(o.device())).cpu().reshape({-1});
      auto b = p->back(w.to(o.device())).cpu().reshape({-1});
      auto sq = p->back_squared(w.to(o.device())).cpu().reshape({-1});
      const double tol = p->name() == "cpu-matrix" || p->name() == "cpu-view-rows" ? 1e-5 : 1e-9;  // float storage
      for (int64_t r = 0; r < m; ++r)
        ASSERT_NEAR(y[r].item<double>(), y_ref[r], tol * (1 + std::abs(y_ref[r])))
            << c.name << " " << p->name() << " ray " << r;
      for (int64_t i = 0; i < n; ++i) {
        ASSERT_NEAR(b[i].item<double>(), b_ref[i], tol * (1 + std::abs(b_ref[i])))
            << c.name << " " << p->name() << " voxel " << i;
        ASSERT_NEAR(sq[i].item<double>(), c_ref[i], tol * (1 + std::abs(c_ref[i])))
            << c.name << " " << p->name() << " subrays " << c.geometry.subrays << " voxel " << i;
      }
    }
  }
}

TEST(Projector, MatchesNaiveReferenceForEveryGeometry) {
  for (const auto& c : all_cases()) expect_naive_reference(c);
}

// A pixel of several sub-rays (a binned detector whose pixels are wider
// than the voxels): forward, back and the squared back projection, whose
// rows must hold each voxel once with the sub-rays' mean length (the square
// of the sum, not the sum of the squares), on every CPU projector.
TEST(Projector, SubRaysMatchTheNaiveMeanOfTheirRaysForEveryGeometry) {
  for (auto c : all_cases()) {
    c.geometry.subrays = 3;
    expect_naive_reference(c);
  }
}

// A pixel of S sub-rays measures what S x S (2D: S) pixels of a detector S
// times finer average, which is what binning them does.
TEST(Projector, SubRaysOfAPixelAreTheMeanOfAFinerDetector) {
  constexpr int kS = 2;
  for (auto c : all_cases()) {
    ProjectionGeometry fine = c.geometry;
    fine.cols *= kS;
    if (!is_2d(fine.type)) fine.rows *= kS;
    for (auto& v : fine.vectors) {
      for (int k = 6; k < 12; ++k) v[k] /= kS;
    }
    c.geometry.subrays = kS;
    const auto x = at::rand({c.volume.voxel_count()}, at::kDouble);
    const at::Tensor coarse = CpuRayProjector(c.geometry, c.volume).forward(x);
    at::Tensor averaged = CpuRayProjector(fine, c.volume).forward(x);
    const int64_t sv = is_2d(fine.type) ? 1 : kS;
    averaged = averaged.reshape({fine.projection_count(), c.geometry.rows, sv, c.geometry.cols, kS}).mean({2, 4});
    EXPECT_LT((coarse.reshape({-1}) - averaged.reshape({-1})).abs().max().item<double>(), 1e-9) << c.name;
  }
}

// PixelRow merges the sub-rays' visits in a table that grows as a pixel
// covers more voxels: each voxel once, sorted, with the sum of its visits'
// lengths, and nothing left over from the pixel traced before.
TEST(PixelRow, MergesTheVisitsOfManySubRaysPerVoxel) {
  VolumeGeometry vol;
  vol.nz = 8;
  vol.ny = vol.nx = 160;
  CircularGeometry wide;  // pixels 40 voxels wide: ~5000 voxels per pixel
  wide.type = GeometryType::cone3d;
  wide.cols = 3;
  wide.rows = 2;
  wide.spacing_u_mm = 40;
  wide.spacing_v_mm = 3;
  wide.source_origin_mm = 400;
  wide.origin_detector_mm = 100;
  wide.angles_rad = {0.4};
  const ProjectionGeometry g = expand(wide);
  const kernel::GridDesc grid = grid_desc(vol);
  const auto views = projection_descs(g);
  PixelRow row;
  for (const int s : {kMaxSubrays, 4, 1, 3}) {  // and back from one ray
    for (int64_t c = 0; c < g.cols; ++c) {
      std::map<int64_t, double> expected;
      kernel::trace_pixel(grid, views[0], false, 1, c, g.rows, g.cols, s, s,
                          [&](int64_t i, double len) { expected[i] += len; });
      row.trace(grid, views[0], false, 1, c, g.rows, g.cols, s, s);
      std::vector<PixelRow::Entry> got = row.entries();
      ASSERT_EQ(got.size(), expected.size()) << s << " sub-rays, column " << c;
      const auto by_voxel = [](const auto& x, const auto& y) { return x.first < y.first; };
      if (s > 1) {
        EXPECT_TRUE(std::is_sorted(got.begin(), got.end(), by_voxel));
      }
      std::sort(got.begin(), got.end(), by_voxel);  // one ray: in order along it
      auto it = expected.begin();
      for (const auto& [voxel, len] : got) {
        EXPECT_EQ(voxel, it->first);
        EXPECT_NEAR(len, it->second, 1e-12 * it->second);
        ++it;
      }
      if (s == kMaxSubrays) {
        EXPECT_GT(row.entries().size(), 2000u);  // the table grew twice
      }
    }
  }
}

TEST(Projector, SubRaysAreCheckedAndTheCudaProjectorRefusesThem) {
  auto c = all_cases()[0];
  for (int bad : {0, -1, kMaxSubrays + 1}) {
    c.geometry.subrays = bad;
    EXPECT_THROW(CpuRayProjector(c.geometry, c.volume), std::invalid_argument) << bad;
  }
  c.geometry.subrays = 2;
  ProjectorOptions o;
  o.kind = ProjectorKind::cuda;
  try {
    make_projector(c.geometry, c.volume, o);
    FAIL() << "expected a refusal";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("sub-rays"), std::string::npos) << e.what();
  }
}

// The solvers run on the CPU: the CUDA projector takes their CPU tensors
// (copied to the device and back) and gives what the CPU projectors give.
TEST(Projector, TheCudaProjectorTakesCpuTensors) {
  if (!cuda_projector_available()) GTEST_SKIP() << "no CUDA device";
  for (const auto& c : all_cases()) {
    ProjectorOptions o;
    o.kind = ProjectorKind::cuda;
    const auto gpu = make_projector(c.geometry, c.volume, o);
    const CpuMatrixProjector cpu(c.geometry, c.volume);
    const at::Tensor x = at::rand({c.volume.voxel_count()}, at::kFloat);
    const at::Tensor y = at::rand({c.geometry.ray_count()}, at::kFloat);
    const at::Tensor ax = gpu->forward(x), aty = gpu->back(y), a2y = gpu->back_squared(y);
    EXPECT_FALSE(ax.is_cuda() || aty.is_cuda() || a2y.is_cuda()) << c.name;
    EXPECT_TRUE(at::allclose(ax.reshape({-1}), cpu.forward(x).reshape({-1}), 1e-4, 1e-5)) << c.name;
    EXPECT_TRUE(at::allclose(aty.reshape({-1}), cpu.back(y).reshape({-1}), 1e-4, 1e-5)) << c.name;
    EXPECT_TRUE(at::allclose(a2y.reshape({-1}), cpu.back_squared(y).reshape({-1}), 1e-4, 1e-5)) << c.name;
  }
}

TEST(Projector, AdjointIdentityForEveryGeometry) {
  std::vector<Case> cases = all_cases();
  for (auto c : all_cases()) {  // and with sub-rays (CPU projectors)
    c.geometry.subrays = 2;
    cases.push_back(c);
  }
  for (const auto& c : cases) {
    for (auto& p : projectors_for(c)) {
      for (auto dtype : {at::kDouble, at::kFloat}) {
        const auto o = opts_for(*p, dtype);
        auto x = at::rand({c.volume.voxel_count()}, o);
        auto y = at::rand({c.geometry.ray_count()}, o);
        const double lhs = (p->forward(x).reshape({-1}) * y).sum().item<double>();
        const double rhs = (x * p->back(y).reshape({-1})).sum().item<double>();
        const double tol = dtype == at::kDouble ? 1e-12 : 1e-5;
        EXPECT_NEAR(lhs, rhs, tol * std::abs(lhs)) << c.name << " " << p->name();
      }
    }
  }
}

TEST(Projector, RaysThatMissOrGrazeTheVolume) {
  // A 4 x 4 grid of 1 mm voxels spans [-2, 2). Horizontal rays (angle pi/2,
  // ray = (1, 0)) at heights y = -3 (miss), -2 (lower face: inside),
  // 2 (upper face: outside, half-open) and 5 (miss).
  ProjectionGeometry g;
  g.type = GeometryType::parallel2d;
  g.cols = 1;
  for (double y : {-3.0, -2.0, 2.0, 5.0, 1.999999}) {
    g.vectors.push_back(from_2d_vector({1.0, 0.0, 0.0, y, 0.0, 1.0}));
  }
  const auto v = volume2d(4, 4);
  for (auto& p : projectors_for({"graze", g, v})) {
    auto y = p->forward(at::ones({4, 4}, opts_for(*p, at::kDouble))).cpu().reshape({-1});
    EXPECT_EQ(y[0].item<double>(), 0.0);
    EXPECT_NEAR(y[1].item<double>(), 4.0, 1e-12);
    EXPECT_EQ(y[2].item<double>(), 0.0);
    EXPECT_EQ(y[3].item<double>(), 0.0);
    EXPECT_NEAR(y[4].item<double>(), 4.0, 1e-9);
    auto b = p->back(at::ones({5}, opts_for(*p, at::kDouble))).cpu();
    EXPECT_TRUE(at::isfinite(b).all().item<bool>());
    // Row 0 (top) is hit once by the ray at y = 1.999999, row 3 (bottom) once
    // by the ray on the lower face.
    EXPECT_NEAR(b.sum().item<double>(), 8.0, 1e-9);
  }
}

TEST(Projector, DiagonalThroughCornersSumsToDiagonal) {
  // A ray along the diagonal passes exactly through voxel corners.
  ProjectionGeometry g;
  g.type = GeometryType::parallel2d;
  g.cols = 1;
  g.vectors.push_back(from_2d_vector({1.0, 1.0, 0.0, 0.0, 1.0, -1.0}));
  for (auto& p : projectors_for({"diag", g, volume2d(8, 8)})) {
    auto y = p->forward(at::ones({8, 8}, opts_for(*p, at::kDouble))).cpu();
    EXPECT_NEAR(y.item<double>(), 8 * std::sqrt(2.0), length_tolerance(*p));
  }
}

TEST(Projector, ConeRaysStopAtTheDetector) {
  // Source at x = -10, detector plane at x = 0 through the centre of a
  // 4 x 4 x 4 cube: only the half of the cube before the detector counts.
  ProjectionGeometry g;
  g.type = GeometryType::cone3d;
  g.cols = 1;
  g.rows = 1;
  g.vectors.push_back({-10, 0.25, 0.25, 0, 0.25, 0.25, 0, 1, 0, 0, 0, 1});
  for (auto& p : projectors_for({"cone", g, volume3d(4, 4, 4)})) {
    auto y = p->forward(at::ones({4, 4, 4}, opts_for(*p, at::kDouble))).cpu();
    EXPECT_NEAR(y.item<double>(), 2.0, 1e-12);
  }
}

TEST(Projector, RejectsWrongSizesAndDtypes) {
  const auto c = all_cases()[0];
  CpuRayProjector p(c.geometry, c.volume);
  EXPECT_THROW(p.forward(at::ones({3}, at::kFloat)), std::invalid_argument);
  EXPECT_THROW(p.forward(at::ones({c.volume.voxel_count()}, at::kInt)), std::invalid_argument);
  EXPECT_THROW(p.back(at::ones({2}, at::kFloat)), std::invalid_argument);
  EXPECT_THROW(CpuRayProjector(c.geometry, volume3d(2, 2, 2)), std::invalid_argument);
}

TEST(Projector, FactoryPicksMatrixWhenItFitsAndRayOtherwise) {
  const auto c = all_cases()[0];
  ProjectorOptions o;
  EXPECT_EQ(make_projector(c.geometry, c.volume, o)->name(), "cpu-matrix");
  o.matrix_budget_bytes = 1.0;
  EXPECT_EQ(make_projector(c.geometry, c.volume, o)->name(), "cpu-ray");
  EXPECT_THROW(parse_projector_kind("gpu"), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon

namespace dxct::recon {
namespace {

TEST(ViewRowsProjector, AgreesWithTheMatrixBitForBitAcrossRuns) {
  // Many views, so that the back projection splits them into chunks.
  const Case c{"fan2d", circular(GeometryType::fan2d, 37, 29), volume2d(21, 19, 0.8)};
  const auto rows = make_view_rows_projector(c.geometry, c.volume);
  const CpuMatrixProjector matrix(c.geometry, c.volume);
  const at::Tensor x = at::rand({c.volume.voxel_count()}, at::kDouble);
  const at::Tensor y = at::rand({c.geometry.ray_count()}, at::kDouble);
  EXPECT_TRUE(at::allclose(rows->forward(x), matrix.forward(x), 1e-12, 1e-12));
  EXPECT_TRUE(at::allclose(rows->back(y), matrix.back(y), 1e-10, 1e-10));
  EXPECT_TRUE(at::allclose(rows->back_squared(y), matrix.back_squared(y), 1e-10, 1e-10));
  EXPECT_TRUE(at::equal(rows->back(y), rows->back(y)));  // a fixed summation order
}

TEST(ViewRowsProjector, RefusesRowsThatDoNotFitTheGeometry) {
  const Case c{"parallel2d", circular(GeometryType::parallel2d, 3, 11), volume2d(8, 8)};
  std::vector<std::shared_ptr<const MatrixRows>> views;
  for (int64_t p = 0; p < 3; ++p) views.push_back(trace_view_rows(c.geometry, p, c.volume));
  auto two = views;
  two.pop_back();
  EXPECT_THROW(ViewRowsProjector(c.geometry, c.volume, two), std::invalid_argument);
  const Case wide{"parallel2d", circular(GeometryType::parallel2d, 1, 13), volume2d(8, 8)};
  views[1] = trace_view_rows(wide.geometry, 0, wide.volume);
  EXPECT_THROW(ViewRowsProjector(c.geometry, c.volume, views), std::invalid_argument);
  EXPECT_THROW(trace_view_rows(c.geometry, 3, c.volume), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
