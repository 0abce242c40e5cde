// recon/solvers/grid_refinement.h: the categorical method coarse to fine.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "recon/geometry/label_grid.h"
#include "recon/projector/cpu_ray_projector.h"
#include "recon/solvers/grid_refinement.h"
#include "tests/recon/disc_scene.h"
#include "tests/recon/fine_scene.h"

namespace dxct::recon {
namespace {

using test_scenes::fine_scene;
using test_scenes::FineScene;
using test_scenes::volume_of;

// Options with the scan-grid run's and the fine grid's step counts.
struct Steps {
  CategoricalOptions categorical;
  GridRefinementOptions refinement;
};
Steps steps(int on_grid, int on_fine) {
  Steps s;
  s.categorical.iterations = on_grid;
  // Every step runs: these tests count the steps that the refinement's own
  // checks take (the settled-labels stop is CategoricalSolver's, tested there).
  s.categorical.stable_label_steps = 0;
  s.refinement.iterations = on_fine;
  return s;
}

TEST(GridRefinement, UpsampledThetaFillsEveryFineVoxelOfItsBlock) {
  for (const VolumeGeometry& coarse : {volume_of(1, 3, 4), volume_of(2, 3, 2)}) {
    const at::Tensor theta = at::softmax(at::randn({coarse.voxel_count(), 3}), 1);
    const at::Tensor fine = upsample_theta(theta, coarse, 2);
    const VolumeGeometry f = refined_volume(coarse, 2);
    ASSERT_EQ(fine.size(0), f.voxel_count());
    const auto t = fine.reshape({f.nz, f.ny, f.nx, 3});
    const auto c = theta.reshape({coarse.nz, coarse.ny, coarse.nx, 3});
    for (int64_t k = 0; k < f.nz; ++k)
      for (int64_t i = 0; i < f.ny; ++i)
        for (int64_t j = 0; j < f.nx; ++j) {
          const int64_t ck = coarse.nz > 1 ? k / 2 : 0;
          EXPECT_TRUE(at::equal(t[k][i][j], c[ck][i / 2][j / 2])) << k << " " << i << " " << j;
        }
    // Back on the scan's grid: each block is its coarse voxel's Theta four
    // (eight) times, so the labels are that Theta's argmax.
    EXPECT_TRUE(at::equal(block_labels(fine, coarse, 2).reshape({-1}), theta.argmax(1).to(at::kByte)));
  }
  EXPECT_THROW(upsample_theta(at::ones({5, 3}), volume_of(1, 3, 4), 2), std::invalid_argument);
  EXPECT_THROW(block_labels(at::ones({12, 3}), volume_of(1, 3, 4), 2), std::invalid_argument);
}

TEST(GridRefinement, BlockLabelsAreTheMajorityOfTheFineLabels) {
  // One coarse voxel, factor 2: four fine voxels over three materials.
  const VolumeGeometry one = volume_of(1, 1, 1);
  auto label = [&](std::vector<float> flat) {
    return block_labels(at::tensor(flat).reshape({4, 3}), one, 2).item<int>();
  };
  // Fine labels 1, 2, 2, 0: material 2.
  EXPECT_EQ(label({0, 1, 0, 0, 0.4f, 0.6f, 0, 0.3f, 0.7f, 0.9f, 0.1f, 0}), 2);
  // Fine labels 1, 2, 1, 2: a tie, the lower material (downsample_labels).
  EXPECT_EQ(label({0, 1, 0, 0, 0, 1, 0, 0.6f, 0.4f, 0, 0.4f, 0.6f}), 1);
}

TEST(GridRefinement, BlockMeanThetaAveragesEachBlocksRows) {
  // 2D: slices are not refined; 3D: 2 x 2 x 2 blocks.
  for (const VolumeGeometry& coarse : {volume_of(1, 2, 3), volume_of(2, 2, 1)}) {
    const VolumeGeometry f = refined_volume(coarse, 2);
    at::Tensor fine = at::rand({f.voxel_count(), 3});
    fine = fine / fine.sum(1, true);
    const at::Tensor mean = block_mean_theta(fine, coarse, 2);
    ASSERT_EQ(mean.size(0), coarse.voxel_count());
    ASSERT_EQ(mean.size(1), 3);
    const auto t = fine.reshape({f.nz, f.ny, f.nx, 3});
    const int64_t fz = coarse.nz > 1 ? 2 : 1;
    for (int64_t z = 0; z < coarse.nz; ++z)
      for (int64_t y = 0; y < coarse.ny; ++y)
        for (int64_t x = 0; x < coarse.nx; ++x) {
          const at::Tensor block = t.slice(0, z * fz, (z + 1) * fz).slice(1, 2 * y, 2 * y + 2).slice(2, 2 * x, 2 * x + 2);
          const int64_t i = (z * coarse.ny + y) * coarse.nx + x;
          EXPECT_TRUE(at::allclose(mean[i], block.reshape({-1, 3}).mean(0), 1e-6, 1e-6)) << "voxel " << i;
        }
    EXPECT_TRUE(at::allclose(mean.sum(1), at::ones({coarse.voxel_count()}), 1e-5, 1e-5));
    // A block of one material keeps it: upsampled one-hot rows come back.
    const at::Tensor one_hot = at::one_hot(at::arange(coarse.voxel_count()) % 3, 3).to(at::kFloat);
    EXPECT_TRUE(at::allclose(block_mean_theta(upsample_theta(one_hot, coarse, 2), coarse, 2), one_hot));
  }
  EXPECT_THROW(block_mean_theta(at::ones({5, 3}), volume_of(1, 2, 3), 2), std::invalid_argument);
}

// "auto" tries 2 unless offsets are on or the 2x grid is over 2^24 voxels.
TEST(GridRefinement, AutoTriesTwiceFinerWhereItCan) {
  CategoricalOptions o;
  std::string why;
  EXPECT_EQ(auto_refinement_factor(volume_of(1, 256, 256), o, &why), 2);
  EXPECT_EQ(why, "");
  EXPECT_EQ(auto_refinement_factor(volume_of(128, 128, 128), o, &why), 2);  // exactly 2^24 fine voxels
  EXPECT_EQ(auto_refinement_factor(volume_of(129, 128, 128), o, &why), 1);
  EXPECT_EQ(why, "its 2x grid would exceed 2^24 voxels");
  o.iterations = 0;  // the start alone: nothing for a finer grid to continue
  EXPECT_EQ(auto_refinement_factor(volume_of(1, 64, 64), o, &why), 1);
  EXPECT_NE(why.find("iterations 0"), std::string::npos) << why;
  o.iterations = 2000;
  o.offsets.enabled = true;
  EXPECT_EQ(auto_refinement_factor(volume_of(1, 64, 64), o, &why), 1);
  EXPECT_EQ(why, "offsets are on");
}

TEST(GridRefinement, CoarseToFineFitsAnObjectFinerThanTheGrid) {
  FineScene s = fine_scene(32, 16);
  const auto [o, r] = steps(600, 300);
  const CategoricalResult on_grid = run_categorical_refined(s.coarse, s.fine, 1, o, r);
  const CategoricalResult refined = run_categorical_refined(s.coarse, s.fine, 2, o, r);
  const double a1 = test_scenes::accuracy(on_grid.labels, s.truth);
  const double a2 = test_scenes::accuracy(refined.labels, s.truth);
  EXPECT_EQ(on_grid.iterations, 600);
  EXPECT_EQ(refined.iterations, 900);
  EXPECT_EQ(refined.labels.numel(), 32 * 32);
  EXPECT_EQ(refined.theta.size(0), 64 * 64);
  EXPECT_TRUE(refined.finite);
  // The run's start is the scan grid's (the fine run starts from its Theta).
  EXPECT_EQ(refined.start.kind, InitKind::sirt);
  EXPECT_EQ(refined.start.iterations, o.init_sirt_iterations);
  EXPECT_GT(refined.start.iterations, 0);
  // The fresh start: the fine grid alone, the categorical iterations.
  GridRefinementOptions fresh = r;
  fresh.start = "fresh";
  const CategoricalResult alone = run_categorical_refined(s.coarse, s.fine, 2, o, fresh);
  EXPECT_EQ(alone.iterations, 600);
  EXPECT_EQ(alone.labels.numel(), 32 * 32);
  // Stopped once its labels settled, the fresh run says so.
  CategoricalOptions settling = o;
  settling.iterations = 3000;
  settling.stable_label_steps = 100;
  RefinementTest how;
  const CategoricalResult settled = run_categorical_refined(s.coarse, s.fine, 2, settling, fresh, {}, &how);
  EXPECT_TRUE(settled.labels_stable);
  EXPECT_LT(settled.iterations, 3000);
  EXPECT_EQ(how.ended, "stable");
  // Factor 1 is the plain scan-grid run.
  EXPECT_TRUE(at::equal(on_grid.labels, CategoricalSolver(s.coarse, o).run().labels));
  // Measured: 94.5% on the grid, 100% refined.
  EXPECT_GT(a2, a1 + 0.03) << "on the grid " << a1 << ", refined " << a2;
  EXPECT_GT(a2, 0.99);
}

// The fine grid's problem: the same rays and data on its own projector,
// without the scan grid's squared back projection.
TEST(GridRefinement, OnProjectorKeepsTheDataAndDropsTheGridsBackProjection) {
  FineScene s = fine_scene(16, 8);
  Problem coarse = s.coarse;
  coarse.squared_backprojection = coarse.projector->back_squared(coarse.weights).reshape({-1});
  const Problem fine = on_projector(coarse, *s.fine_projector);
  EXPECT_EQ(fine.projector, s.fine_projector.get());
  EXPECT_FALSE(fine.squared_backprojection.defined());
  EXPECT_TRUE(fine.tau.is_same(coarse.tau));
  EXPECT_TRUE(fine.weights.is_same(coarse.weights));
  EXPECT_EQ(fine.mu_per_mm, coarse.mu_per_mm);
  EXPECT_EQ(CategoricalSolver(fine, CategoricalOptions{}).theta().size(0), 32 * 32);
}

// The automatic test (grid_refinement.h): the fine grid is kept only when
// its labels fit the data far better than the scan grid's.
TEST(GridRefinement, AutomaticKeepsTheFineGridForAnObjectFinerThanTheGrid) {
  FineScene s = fine_scene(32, 16);
  auto [o, r] = steps(600, 300);
  const CategoricalResult always = run_categorical_refined(s.coarse, s.fine, 2, o, r);
  r.automatic = true;
  r.probe_iterations = 100;
  RefinementTest test;
  const CategoricalResult automatic = run_categorical_refined(s.coarse, s.fine, 2, o, r, {}, &test);
  EXPECT_TRUE(test.kept);
  EXPECT_EQ(test.fine_iterations, 300);
  EXPECT_LE(test.probe_ratio, r.probe_ratio);
  EXPECT_LE(test.final_ratio, r.keep_ratio);
  EXPECT_GT(test.seconds_on_fine, 0.0);
  // The probe only measures: the result is the plain refinement's.
  EXPECT_TRUE(at::equal(automatic.labels, always.labels));
  EXPECT_EQ(automatic.iterations, 900);
  EXPECT_GT(test_scenes::accuracy(automatic.labels, s.truth), 0.99);
  // Cancelled during the fine run: the scan grid's result.
  const CategoricalResult cancelled =
      run_categorical_refined(s.coarse, s.fine, 2, o, r, [](int it, int) { return it < 650; }, &test);
  EXPECT_FALSE(test.kept);
  EXPECT_EQ(test.fine_iterations, 50);
  EXPECT_EQ(cancelled.iterations, 600);
  EXPECT_EQ(cancelled.theta.size(0), 32 * 32);
}

// The fine run ends once the fine labels' residual stops falling
// (min_decline between checks), with an explicit factor as in "auto".
TEST(GridRefinement, FineRunEndsWhenItsResidualStopsFalling) {
  FineScene s = fine_scene(32, 16);
  auto [o, r] = steps(600, 2000);
  r.probe_iterations = 100;
  r.check_iterations = 100;
  RefinementTest test;
  std::vector<std::pair<int, int>> calls;
  const CategoricalResult refined = run_categorical_refined(s.coarse, s.fine, 2, o, r, [&](int it, int total) {
    calls.emplace_back(it, total);
    return true;
  }, &test);
  EXPECT_TRUE(test.kept);
  EXPECT_EQ(test.ended, "converged");
  EXPECT_LT(test.fine_iterations, 2000);
  EXPECT_GE(test.fine_iterations, 200);  // the probe, then at least one check
  EXPECT_EQ(test.fine_iterations % 100, 0);
  EXPECT_EQ(refined.iterations, 600 + test.fine_iterations);
  EXPECT_GT(test_scenes::accuracy(refined.labels, s.truth), 0.99);
  ASSERT_FALSE(calls.empty());
  EXPECT_EQ(calls.back(), std::make_pair(2600, 2600));  // the bar ends where the run does
  // Without checks every step runs.
  r.check_iterations = 0;
  r.iterations = 400;
  run_categorical_refined(s.coarse, s.fine, 2, o, r, {}, &test);
  EXPECT_EQ(test.ended, "iterations");
  EXPECT_EQ(test.fine_iterations, 400);
  // A decline that few checks see ends it early, at a check (probe 120, then
  // every 50; a residual that falls to 0 goes on to the next); "auto" decides
  // on that run's labels.
  r.probe_iterations = 120;
  r.check_iterations = 50;
  r.min_decline = 0.999;
  r.automatic = true;
  r.probe_ratio = 1e9;
  r.keep_ratio = 1e9;
  run_categorical_refined(s.coarse, s.fine, 2, o, r, {}, &test);
  EXPECT_EQ(test.ended, "converged");
  EXPECT_GT(test.fine_iterations, 120);
  EXPECT_LT(test.fine_iterations, 400);
  EXPECT_EQ((test.fine_iterations - 120) % 50, 0) << test.fine_iterations;
  EXPECT_TRUE(std::isfinite(test.final_ratio));
  EXPECT_TRUE(test.kept);
}

TEST(GridRefinement, AutomaticStaysOnTheScanGridForAnObjectMadeOfItsVoxels) {
  // The same scene's block-majority labels rendered on the scan's grid: the
  // scan grid holds the object exactly.
  FineScene s = fine_scene(32, 16);
  const at::Tensor mu = at::tensor(std::vector<float>(s.coarse.mu_per_mm.begin(), s.coarse.mu_per_mm.end()));
  const at::Tensor exact = s.coarse_projector->forward(mu.index_select(0, s.truth)).reshape({-1});
  const auto use_data = [&s](const at::Tensor& tau) {
    for (Problem* p : {&s.coarse, &s.fine}) {
      p->tau = tau;
      p->squared_backprojection = at::Tensor();
      *p = prepared(*p);
    }
  };
  auto [o, r] = steps(600, 300);
  r.automatic = true;
  r.probe_iterations = 100;
  RefinementTest test;
  // Exact data that the scan grid's labels fit with residual 0: no fine step.
  use_data(exact);
  const CategoricalResult exact_fit = run_categorical_refined(s.coarse, s.fine, 2, o, r, {}, &test);
  ASSERT_EQ(exact_fit.residual, 0.0);
  EXPECT_FALSE(test.kept);
  EXPECT_EQ(test.ended, "exact");
  EXPECT_EQ(test.fine_iterations, 0);
  EXPECT_EQ(exact_fit.iterations, 600);
  // An explicit factor refines it anyway: there is no ratio to a residual of
  // 0, and the convergence checks compare the fine residuals themselves.
  GridRefinementOptions forced = r;
  forced.automatic = false;
  const CategoricalResult refined_anyway = run_categorical_refined(s.coarse, s.fine, 2, o, forced, {}, &test);
  EXPECT_TRUE(test.kept);
  EXPECT_TRUE(refined_anyway.finite);
  EXPECT_FALSE(std::isfinite(test.final_ratio));
  EXPECT_EQ(refined_anyway.iterations, 600 + test.fine_iterations);
  EXPECT_EQ(refined_anyway.labels.numel(), 32 * 32);
  // With a little noise (what every scan has) the fine grid fits no better.
  at::manual_seed(5);
  use_data(exact + 2e-3 * at::randn_like(exact));
  std::vector<std::pair<int, int>> calls;
  const CategoricalResult automatic = run_categorical_refined(s.coarse, s.fine, 2, o, r, [&](int it, int total) {
    calls.emplace_back(it, total);
    return true;
  }, &test);
  const CategoricalResult on_grid = CategoricalSolver(s.coarse, o).run();
  EXPECT_FALSE(test.kept);
  EXPECT_GT(test.probe_ratio, r.probe_ratio);
  EXPECT_TRUE(std::isnan(test.final_ratio));
  EXPECT_EQ(test.fine_iterations, 100);  // stopped at the probe
  // The scan grid's result, unchanged; the progress bar ends at its total.
  EXPECT_TRUE(at::equal(automatic.labels, on_grid.labels));
  EXPECT_EQ(automatic.iterations, 600);
  EXPECT_EQ(automatic.theta.size(0), 32 * 32);
  EXPECT_DOUBLE_EQ(automatic.residual, on_grid.residual);
  ASSERT_FALSE(calls.empty());
  EXPECT_EQ(calls.back(), std::make_pair(900, 900));
  EXPECT_EQ(calls[calls.size() - 2], std::make_pair(700, 900));
  // Past the probe, the final check decides alone: with a keep ratio no fit
  // reaches, the scan grid's result after every fine step.
  r.probe_ratio = 1e9;
  r.keep_ratio = 1e-12;
  run_categorical_refined(s.coarse, s.fine, 2, o, r, {}, &test);
  EXPECT_FALSE(test.kept);
  EXPECT_EQ(test.fine_iterations, 300);
  EXPECT_GT(test.final_ratio, r.keep_ratio);
}

TEST(GridRefinement, ReportsProgressOverBothRunsAndStopsWhenCancelled) {
  FineScene s = fine_scene(16, 8);
  const auto [o, r] = steps(20, 10);
  std::vector<std::pair<int, int>> calls;
  run_categorical_refined(s.coarse, s.fine, 2, o, r, [&](int it, int total) {
    calls.emplace_back(it, total);
    return true;
  });
  ASSERT_EQ(calls.size(), 30u);
  EXPECT_EQ(calls.front(), std::make_pair(1, 30));
  EXPECT_EQ(calls[20], std::make_pair(21, 30));
  EXPECT_EQ(calls.back(), std::make_pair(30, 30));
  // Cancelled during the scan-grid run: no fine run, labels on the scan grid.
  const CategoricalResult stopped =
      run_categorical_refined(s.coarse, s.fine, 2, o, r, [](int it, int) { return it < 5; });
  EXPECT_EQ(stopped.iterations, 5);
  EXPECT_EQ(stopped.labels.numel(), 16 * 16);
}

TEST(GridRefinement, RefusesWhatItCannotDo) {
  FineScene s = fine_scene(16, 8);
  CategoricalOptions o;
  o.iterations = 2;
  GridRefinementOptions r;
  // The fine problem must be the scan grid refined by the factor.
  EXPECT_THROW(run_categorical_refined(s.coarse, s.fine, 3, o, r), std::invalid_argument);
  EXPECT_THROW(run_categorical_refined(s.coarse, s.coarse, 2, o, r), std::invalid_argument);
  EXPECT_THROW(run_categorical_refined(s.coarse, s.fine, 0, o, r), std::invalid_argument);
  CategoricalOptions with_offsets = o;
  with_offsets.offsets.enabled = true;
  EXPECT_THROW(run_categorical_refined(s.coarse, s.fine, 2, with_offsets, r), std::invalid_argument);
  using Edit = void (*)(GridRefinementOptions&);
  for (Edit bad : {Edit{[](GridRefinementOptions& g) { g.iterations = -1; }},
                   Edit{[](GridRefinementOptions& g) { g.tv_factor = -1; }},
                   Edit{[](GridRefinementOptions& g) { g.tv_factor = NAN; }},
                   Edit{[](GridRefinementOptions& g) { g.start = "scratch"; }},
                   Edit{[](GridRefinementOptions& g) { g.probe_iterations = -1; }},
                   Edit{[](GridRefinementOptions& g) { g.probe_ratio = 0; }},
                   Edit{[](GridRefinementOptions& g) { g.check_iterations = -1; }},
                   Edit{[](GridRefinementOptions& g) { g.min_decline = 1; }},
                   Edit{[](GridRefinementOptions& g) { g.min_decline = -0.1; }},
                   Edit{[](GridRefinementOptions& g) { g.min_decline = NAN; }},
                   Edit{[](GridRefinementOptions& g) { g.keep_ratio = NAN; }},
                   Edit{[](GridRefinementOptions& g) {
                     g.automatic = true;
                     g.start = "fresh";
                   }}}) {
    GridRefinementOptions g;
    bad(g);
    EXPECT_THROW(g.validate(), std::invalid_argument);
    EXPECT_THROW(run_categorical_refined(s.coarse, s.fine, 2, o, g), std::invalid_argument);
  }
}

}  // namespace
}  // namespace dxct::recon
