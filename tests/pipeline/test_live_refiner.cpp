#include "pipeline/live_refiner.h"

#include <algorithm>
#include <filesystem>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/projector/view_rows_projector.h"
#include "recon/solvers/grid_refinement.h"
#include "tests/pipeline/live_scene.h"
#include "tests/recon/fine_scene.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::pipeline {
namespace {

using test_scenes::accuracy;
using test_scenes::make_live_scene;

RefinerOptions fast_options() {
  RefinerOptions o;
  o.round_iterations = 60;
  o.final_iterations = 300;
  o.categorical.iterations = 200;  // the final round's offline run
  o.refinement.automatic = false;  // on the scan's grid (RefinedFinal tries the 2x grid)
  return o;
}

// A refiner fed the views one by one, a round after every `every` of them,
// then the final round (returned).
RoundResult rounds_then_final(const storage::ScanHeader& header, const std::vector<PreparedView>& views,
                              const RefinerOptions& options, size_t every) {
  LiveRefiner refiner(header, options);
  for (size_t k = 0; k < views.size(); ++k) {
    refiner.add_view(views[k]);
    if (k % every == every - 1) refiner.run_round(false);
  }
  return refiner.run_round(true);
}

TEST(LiveRefiner, SquaredBackProjectionIsTheSumOfTheViews) {
  auto s = make_live_scene(12, 24);
  LiveRefiner refiner(s.header, fast_options());
  for (auto& v : s.views) EXPECT_TRUE(refiner.add_view(v));
  EXPECT_FALSE(refiner.add_view(s.views[3]));  // duplicates are ignored
  EXPECT_EQ(refiner.view_count(), 12);
  EXPECT_EQ(refiner.pending_views(), 12);
  // A one-iteration round must see exactly the full scene's c: the same
  // solver state as an offline solver built on the whole problem.
  RefinerOptions o = fast_options();
  o.round_iterations = 1;
  LiveRefiner one(s.header, o);
  for (auto& v : s.views) one.add_view(v);
  const RoundResult live = one.run_round(false);
  recon::CategoricalOptions co;
  co.iterations = 1;
  recon::CategoricalSolver offline(s.disc.problem, co);
  const auto r = offline.run();
  EXPECT_NEAR(live.residual, r.residual, 1e-4 * (1 + r.residual));
  EXPECT_NEAR(live.mean_confidence, r.mean_confidence, 1e-5);
  EXPECT_EQ(one.pending_views(), 0);
}

TEST(LiveRefiner, RoundsConvergeAsViewsArrive) {
  auto s = make_live_scene(24, 32);
  LiveRefiner refiner(s.header, fast_options());
  EXPECT_THROW(refiner.run_round(false), std::runtime_error);  // nothing yet
  std::vector<RoundResult> rounds;
  for (size_t k = 0; k < s.views.size(); ++k) {
    refiner.add_view(s.views[k]);
    if (k % 6 == 5) rounds.push_back(refiner.run_round(false));
  }
  std::vector<RoundResult> warm;  // the final round's warm run, published first
  rounds.push_back(refiner.run_round(true, {}, [&](const RoundResult& r) { warm.push_back(r); }));
  ASSERT_EQ(warm.size(), 1u);
  EXPECT_FALSE(warm[0].final);
  EXPECT_EQ(warm[0].iterations, 300);
  EXPECT_EQ(warm[0].round + 1, rounds.back().round);
  EXPECT_EQ(warm[0].projections, 24);
  ASSERT_EQ(rounds.size(), 5u);
  EXPECT_EQ(rounds.front().projections, 6);
  EXPECT_EQ(rounds.back().projections, 24);
  EXPECT_TRUE(rounds.back().final);
  EXPECT_EQ(rounds.back().iterations, 200);  // the offline run's
  EXPECT_EQ(rounds.back().final_kept, "warm");  // 24 views: the rounds' state fits better
  EXPECT_EQ(rounds.back().labels, warm[0].labels);
  EXPECT_EQ(rounds.back().changed_voxels, 0);
  for (size_t k = 0; k + 1 < rounds.size(); ++k) EXPECT_EQ(rounds[k].final_kept, "");
  EXPECT_EQ(rounds.front().changed_voxels, 32 * 32);  // nothing to compare with
  EXPECT_LT(rounds.back().changed_voxels, rounds[1].changed_voxels + 1);
  for (const auto& r : rounds) {
    ASSERT_EQ(r.labels.size(), 32u * 32u);
    ASSERT_EQ(r.confidence.size(), 32u * 32u);
    for (float c : r.confidence) ASSERT_TRUE(c >= 1.0f / 3 - 1e-5f && c <= 1.0f + 1e-5f);
  }
  EXPECT_GE(accuracy(rounds.back().labels, s.disc.truth), 0.99);
  EXPECT_GT(rounds.back().mean_confidence, 0.95);
  // As good as an offline run with the same iterations in all.
  recon::CategoricalOptions co;
  co.iterations = 4 * 60 + 300;
  const auto offline = recon::CategoricalSolver(s.disc.problem, co).run();
  EXPECT_GE(accuracy(rounds.back().labels, s.disc.truth) + 0.005,
            test_scenes::accuracy(std::vector<uint8_t>(offline.labels.data_ptr<uint8_t>(),
                                                       offline.labels.data_ptr<uint8_t>() + offline.labels.numel()),
                                  s.disc.truth));
}

TEST(LiveRefiner, StableMeansMoreViewsDoNotChangeTheSegmentation) {
  // One view at a time, a round after each: the first round flagged stable
  // comes well before the last view, and its segmentation is (nearly) the
  // one that all views give.
  auto s = make_live_scene(60, 32);
  LiveRefiner refiner(s.header, fast_options());
  std::vector<uint8_t> at_stop;
  int64_t stop_views = 0, stable_since = 0;
  for (auto& v : s.views) {
    refiner.add_view(v);
    const RoundResult r = refiner.run_round(false);
    EXPECT_LE(r.uncertain_voxels, 32 * 32);
    if (r.stable && at_stop.empty()) {
      at_stop = r.labels;
      stop_views = r.projections;
      stable_since = r.stable_since_projections;
    }
  }
  const RoundResult last = refiner.run_round(true);
  ASSERT_FALSE(at_stop.empty()) << "never stable";
  EXPECT_LT(stop_views, 45);
  EXPECT_EQ(stable_since, stop_views - kStableRounds + 1);
  EXPECT_TRUE(last.stable);
  int64_t differ = 0;
  for (size_t i = 0; i < at_stop.size(); ++i) differ += at_stop[i] != last.labels[i];
  EXPECT_LE(differ, 32 * 32 / 200) << "stable at " << stop_views << " views";
  EXPECT_GE(accuracy(at_stop, s.disc.truth), accuracy(last.labels, s.disc.truth) - 0.005);
}

class RefinerCheckpoint : public test_support::TempDirTest {};

TEST_F(RefinerCheckpoint, ARestartContinuesFromTheLastRound) {
  auto s = make_live_scene(16, 24);
  RefinerOptions o = fast_options();
  o.checkpoint_dir = dir_ / "checkpoint";
  RoundResult before;
  {
    LiveRefiner refiner(s.header, o);
    for (auto& v : s.views) refiner.add_view(v);
    refiner.run_round(false);
    before = refiner.run_round(false);
  }
  ASSERT_TRUE(std::filesystem::exists(dir_ / "checkpoint" / "theta.f32"));
  LiveRefiner restarted(s.header, o);
  ASSERT_TRUE(restarted.load_checkpoint());
  EXPECT_EQ(restarted.rounds_done(), 2);
  for (auto& v : s.views) restarted.add_view(v);
  const RoundResult next = restarted.run_round(false);
  EXPECT_EQ(next.round, 3);
  // Warm: it starts where round 2 ended, so few labels change and the
  // residual does not go up much.
  EXPECT_LT(next.changed_voxels, 24 * 24 / 20);
  EXPECT_LE(next.residual, before.residual * 1.05 + 1e-6);

  // A checkpoint of another volume or material count is not used.
  auto other = make_live_scene(16, 20);
  LiveRefiner foreign(other.header, o);
  EXPECT_FALSE(foreign.load_checkpoint());
  std::filesystem::resize_file(dir_ / "checkpoint" / "theta.f32", 10);
  LiveRefiner truncated(s.header, o);
  EXPECT_FALSE(truncated.load_checkpoint());
}

TEST(LiveRefiner, RefusesBadViewsAndOptions) {
  auto s = make_live_scene(4, 16);
  LiveRefiner refiner(s.header, fast_options());
  PreparedView v = s.views[0];
  v.tau.pop_back();
  EXPECT_THROW(refiner.add_view(v), std::invalid_argument);
  RefinerOptions o = fast_options();
  o.round_iterations = 0;
  EXPECT_THROW(LiveRefiner(s.header, o), std::invalid_argument);
  o = fast_options();
  o.round_seconds = -1;
  EXPECT_THROW(LiveRefiner(s.header, o), std::invalid_argument);
}

TEST(LiveRefiner, ARoundPastItsTimeEndsWhenNewViewsWaitButTheFinalRoundRunsInFull) {
  auto s = make_live_scene(8, 16);
  RefinerOptions o = fast_options();
  o.round_seconds = 1e-9;
  LiveRefiner refiner(s.header, o);
  for (int k = 0; k < 5; ++k) refiner.add_view(s.views[k]);
  EXPECT_EQ(refiner.run_round(false).iterations, 60);  // nothing waits
  // A view arrives during the third step: the round ends after it.
  const RoundResult cut = refiner.run_round(false, [&](int it, int) {
    if (it == 3) refiner.add_view(s.views[5]);
    return true;
  });
  EXPECT_EQ(cut.iterations, 3);
  EXPECT_EQ(cut.projections, 5);
  EXPECT_EQ(refiner.pending_views(), 1);
  // After the end of the scan the last ordinary round makes way for the final one.
  refiner.end_of_scan();
  EXPECT_EQ(refiner.run_round(false).iterations, 1);
  int warm_iterations = 0;
  const RoundResult final = refiner.run_round(
      true,
      [&](int it, int) {
        if (it == 3) refiner.add_view(s.views[6]);
        return true;
      },
      [&](const RoundResult& warm) { warm_iterations = warm.iterations; });
  EXPECT_EQ(warm_iterations, 300);
  EXPECT_EQ(final.iterations, 200);  // then the offline run, in full too
}

// The final round also makes the offline run of the same views and keeps
// the better fit, so that a warm start spoilt by how the rounds fell (here:
// one step per round, none in the final) cannot make the final result worse
// than `dxct reconstruct` of the recorded scan.
TEST(LiveRefiner, TheFinalRoundKeepsTheOfflineRunWhenItFitsBetter) {
  auto s = make_live_scene(12, 24);
  RefinerOptions o = fast_options();
  o.round_iterations = 1;
  o.final_iterations = 0;
  o.categorical.init = recon::InitKind::sirt;
  const RoundResult with = rounds_then_final(s.header, s.views, o, 4);
  recon::CategoricalOptions co = o.categorical;
  const auto offline = recon::CategoricalSolver(s.disc.problem, co).run();
  EXPECT_EQ(with.final_kept, "offline");
  EXPECT_EQ(with.iterations, 200);
  EXPECT_NEAR(with.residual, offline.residual, 1e-4 * (1 + offline.residual));
  const std::vector<uint8_t> offline_labels(offline.labels.data_ptr<uint8_t>(),
                                            offline.labels.data_ptr<uint8_t>() + offline.labels.numel());
  EXPECT_EQ(accuracy(with.labels, s.disc.truth), accuracy(offline_labels, s.disc.truth));
  EXPECT_GE(accuracy(with.labels, s.disc.truth), 0.99);

  o.final_offline_run = false;  // the warm state alone: 3 steps in all
  const RoundResult without = rounds_then_final(s.header, s.views, o, 4);
  EXPECT_EQ(without.final_kept, "warm");
  EXPECT_EQ(without.iterations, 0);
  EXPECT_GT(without.residual, 2 * with.residual);
  EXPECT_LT(accuracy(without.labels, s.disc.truth), accuracy(with.labels, s.disc.truth));
}

// The final round's offline run refines the grid as dxct reconstruct's
// grid_refinement "auto" does: for an object finer than the scan's grid it
// keeps the 2x grid, with the same labels as run_categorical_refined, its
// Theta on the scan's grid (the block mean) and the labels' residual there.
class RefinedFinal : public test_support::TempDirTest {};

TEST_F(RefinedFinal, TheFinalRoundRefinesTheGridAsReconstructDoes) {
  recon::test_scenes::FineScene fine = recon::test_scenes::fine_scene(32, 16);
  storage::ScanHeader header;
  std::vector<PreparedView> views;
  test_scenes::split_into_views(fine.coarse, header, views);
  RefinerOptions o = fast_options();
  o.refinement.automatic = true;
  o.categorical.iterations = 600;
  o.refinement.iterations = 300;  // the probe at 100, no other check before 350
  o.refinement.probe_iterations = 100;
  o.checkpoint_dir = dir_ / "checkpoint";
  const RoundResult refined = rounds_then_final(header, views, o, 8);
  recon::GridRefinementOptions ro = o.refinement;
  ro.automatic = true;
  recon::RefinementTest test;
  const recon::CategoricalResult offline =
      recon::run_categorical_refined(fine.coarse, fine.fine, 2, o.categorical, ro, {}, &test);
  ASSERT_TRUE(test.kept);
  EXPECT_EQ(refined.final_kept, "offline");
  EXPECT_EQ(refined.grid_refinement, 2);
  EXPECT_EQ(refined.refinement_tried, 2);
  ASSERT_TRUE(refined.refinement_test.has_value());
  EXPECT_TRUE(refined.refinement_test->kept);
  EXPECT_EQ(refined.iterations, offline.iterations);
  ASSERT_EQ(refined.labels.size(), 32u * 32u);
  const double a = accuracy(refined.labels, fine.truth);
  const std::vector<uint8_t> offline_labels(offline.labels.data_ptr<uint8_t>(),
                                            offline.labels.data_ptr<uint8_t>() + offline.labels.numel());
  // The live problem's projector differs from the test's in summation order
  // only: a voxel or two may fall the other way.
  EXPECT_NEAR(a, accuracy(offline_labels, fine.truth), 2.0 / (32 * 32));
  EXPECT_GT(a, 0.99);
  // Confidence: the block mean's theta of each published label.
  const at::Tensor mean_theta = recon::block_mean_theta(offline.theta, header.volume, 2);
  const at::Tensor label_theta = mean_theta.gather(1, offline.labels.reshape({-1, 1}).to(at::kLong));
  EXPECT_NEAR(refined.mean_confidence, label_theta.mean().item<double>(), 1e-3);
  ASSERT_EQ(refined.confidence.size(), 32u * 32u);
  EXPECT_EQ(refined.uncertain_voxels,
            std::count_if(refined.confidence.begin(), refined.confidence.end(), [](float c) { return c <= 0.99f; }));
  // The residual is the labels' on the scan's grid (as reconstruct's summary).
  std::vector<float> mu(fine.coarse.mu_per_mm.begin(), fine.coarse.mu_per_mm.end());
  const at::Tensor x = at::tensor(mu).index_select(
      0, at::tensor(at::ArrayRef<uint8_t>(refined.labels), at::kByte).to(at::kLong));
  const at::Tensor e = fine.coarse_projector->forward(x).reshape({-1}) - fine.coarse.tau;
  EXPECT_NEAR(refined.residual, (e * e).sum().item<double>(), 1e-4 * (1 + refined.residual));
  // The checkpoint holds Theta on the scan's grid: a restart loads it.
  LiveRefiner restarted(header, o);
  EXPECT_TRUE(restarted.load_checkpoint());

  // Stopped during the fine run (the warm run's 300 steps, the scan grid's
  // 600, then 50 fine ones): the scan grid's result, and its checkpoint.
  std::filesystem::remove_all(o.checkpoint_dir);
  {
    LiveRefiner refiner(header, o);
    for (const auto& v : views) refiner.add_view(v);
    const RoundResult stopped = refiner.run_round(true, [](int it, int) { return it < 950; });
    ASSERT_TRUE(stopped.refinement_test.has_value());
    EXPECT_EQ(stopped.refinement_test->ended, "cancelled");
    EXPECT_EQ(stopped.refinement_test->fine_iterations, 50);
    EXPECT_EQ(stopped.grid_refinement, 1);
    EXPECT_EQ(stopped.labels.size(), 32u * 32u);
    LiveRefiner after_stop(header, o);
    EXPECT_TRUE(after_stop.load_checkpoint());
  }

  // On the scan's grid alone (grid_refinement 1): the plain offline run.
  o.refinement.automatic = false;
  o.checkpoint_dir.clear();
  const RoundResult on_grid = rounds_then_final(header, views, o, 8);
  EXPECT_EQ(on_grid.grid_refinement, 1);
  EXPECT_EQ(on_grid.refinement_tried, 1);
  EXPECT_FALSE(on_grid.refinement_test.has_value());
  EXPECT_LT(accuracy(on_grid.labels, fine.truth), a - 0.02);
}

// Where the scan's grid holds the object, "auto" tries the 2x grid, does not
// keep it, and the final round is the one on the scan's grid alone.
TEST(LiveRefiner, AFineGridNotKeptLeavesTheFinalRoundAsOnTheScansGrid) {
  auto s = make_live_scene(12, 24);
  const auto final_round = [&](bool refinement_auto) {
    RefinerOptions o = fast_options();
    o.refinement.automatic = refinement_auto;
    o.refinement.probe_iterations = 50;
    return rounds_then_final(s.header, s.views, o, 4);
  };
  const RoundResult tried = final_round(true);
  const RoundResult plain = final_round(false);
  ASSERT_TRUE(tried.refinement_test.has_value());
  EXPECT_FALSE(tried.refinement_test->kept);
  EXPECT_EQ(tried.refinement_tried, 2);
  EXPECT_EQ(tried.grid_refinement, 1);
  EXPECT_EQ(tried.labels, plain.labels);
  EXPECT_EQ(tried.final_kept, plain.final_kept);
  EXPECT_NEAR(tried.residual, plain.residual, 1e-6 * (1 + plain.residual));
}

TEST(LiveRefiner, OverTheMatrixBudgetRoundsProjectMatrixFreeWithTheSameResult) {
  auto s = make_live_scene(10, 24);
  RefinerOptions kept = fast_options();
  RefinerOptions over = fast_options();
  // Room for the rows of four views.
  const auto one = recon::trace_view_rows(s.header.geometry, 0, s.header.volume);
  over.projector.matrix_budget_bytes = 4.5 * one->bytes();
  LiveRefiner a(s.header, kept), b(s.header, over);
  std::vector<RoundResult> ra, rb;
  for (size_t k = 0; k < s.views.size(); ++k) {
    a.add_view(s.views[k]);
    b.add_view(s.views[k]);
    if (k == 1 || k == 6) {  // before and after b gives up its rows
      EXPECT_EQ(b.keeps_matrix_rows(), k == 1);
      EXPECT_TRUE(a.keeps_matrix_rows());
      ra.push_back(a.run_round(false));
      rb.push_back(b.run_round(false));
    }
  }
  ra.push_back(a.run_round(true));
  rb.push_back(b.run_round(true));
  for (size_t r = 0; r < ra.size(); ++r) {
    EXPECT_NEAR(ra[r].residual, rb[r].residual, 1e-3 * (1 + ra[r].residual)) << "round " << r;
    int64_t differ = 0;
    for (size_t i = 0; i < ra[r].labels.size(); ++i) differ += ra[r].labels[i] != rb[r].labels[i];
    EXPECT_LE(differ, 2) << "round " << r;
  }
}

TEST(LiveRefiner, MaskedRaysAndAnAllAirStartStayFinite) {
  auto s = make_live_scene(8, 16);
  LiveRefiner refiner(s.header, fast_options());
  for (auto& v : s.views) {
    for (size_t i = 0; i < v.weights.size(); i += 3) {
      v.weights[i] = 0.0f;
      v.tau[i] = 0.0f;
    }
    refiner.add_view(v);
  }
  const RoundResult r = refiner.run_round(true);
  EXPECT_TRUE(r.finite);
  EXPECT_GE(accuracy(r.labels, s.disc.truth), 0.95);
}

}  // namespace
}  // namespace dxct::pipeline
