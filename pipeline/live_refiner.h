// The recon stage of the live pipeline: refinement rounds of the categorical
// solver over every view received so far, each warm-started from the last
// round's Theta.
//
// Views come in one at a time from the preprocessing thread (add_view); each
// adds its share (A_j o A_j)^T w_j to the squared-length back projection c,
// so a round never recomputes c, and its rows of the system matrix are
// traced once (recon/projector/view_rows_projector.h), so a round never
// rebuilds the matrix. A round takes the views present when it
// starts (later ones wait for the next round: a reconstruction slower than
// the scanner only makes rounds take in more views each), runs
// round_iterations solver steps, or fewer when round_seconds have passed and
// new views wait (from the last Theta softened towards
// uniform by the share of views that are new) and reports labels, confidence max_k theta,
// residual and the number of voxels whose label changed. The final round,
// after the end of the scan, runs final_iterations steps. With
// final_offline_run that warm run becomes a round of its own (published
// first), and the final round is then the run an offline `dxct reconstruct`
// of the same views would make (the method's own start and
// categorical.iterations, and the grid refinement of its grid_refinement
// "auto": refinement.automatic) or the warm run, whichever fits the data
// better (the lower residual of its labels; a kept fine grid's on the fine
// grid): the warm start depends on how many views each round took in, which
// depends on the machine's load, and on a busy machine it can end in a worse minimum
// than the offline run's (48^2, 24 views at 5e4 photons: 95.31% against
// 96.48% once, 100% when the rounds ran undisturbed).
//
// Checkpoints: after every round Theta and the round counter are written to
// checkpoint_dir (theta.f32 + checkpoint.json, atomically); a restarted
// pipeline loads them and continues from there instead of starting over.
// Thread-safe: add_view from one thread while run_round runs on another.
// Tests: tests/pipeline/test_live_refiner.cpp.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <ATen/Tensor.h>

#include "pipeline/view_preprocessor.h"
#include "recon/projector/matrix_rows.h"
#include "recon/projector/projector.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/grid_refinement.h"
#include "storage/scan_folder.h"

namespace dxct::pipeline {

constexpr int kStableRounds = 3;

struct RefinerOptions {
  // Its iterations are the final round's offline run's (final_offline_run).
  recon::CategoricalOptions categorical;
  int round_iterations = 100;
  int final_iterations = 400;
  // A round that has run this long while new views wait (or after the end
  // of the scan, when the final round waits) ends early, so that they are
  // taken in soon (the latency target); 0: rounds always run all
  // round_iterations steps. The final round is never cut.
  double round_seconds = 0.4;
  // The final round also makes the offline run and keeps the better fit
  // (above); false: the final round is the warm-started run alone.
  bool final_offline_run = true;
  // With refinement.automatic (the default) that offline run refines the
  // grid as dxct reconstruct's grid_refinement "auto" does
  // (recon/solvers/grid_refinement.h): the scan grid's run continued on the
  // 2x grid, kept only when its labels fit the data far better than the scan
  // grid's run (up to refinement.iterations more steps, on 8x the voxels in
  // 3D); false: the scan's grid alone (grid_refinement 1). A kept fine grid that also fits better than the warm run is the
  // final round: labels on the scan's grid by block majority, Theta there
  // (state, checkpoint, confidence) the block mean. A fine grid that cannot
  // be built or run (out of memory) leaves the offline run on the scan's
  // grid (RoundResult::refinement_failed).
  recon::GridRefinementOptions refinement = [] {
    recon::GridRefinementOptions automatic;
    automatic.automatic = true;
    return automatic;
  }();
  recon::ProjectorOptions projector;
  std::filesystem::path checkpoint_dir;  // empty: no checkpoints
  void validate() const;                 // throws std::invalid_argument
};

struct RoundResult {
  int round = 0;  // 1-based
  bool final = false;
  int64_t projections = 0;
  int iterations = 0;
  // sum_r w_r e_r^2 of the labels on the scan's grid (a kept fine grid's
  // block labels too, as dxct reconstruct reports them: they can fit worse
  // than the warm run's, which the fine labels themselves beat).
  double residual = 0.0;
  // Confidence: theta of each voxel's label (max_k theta but for a kept fine
  // grid's block labels, under its block mean); its mean, the share above 0.99.
  double mean_confidence = 0.0;
  double confident_fraction = 0.0;
  int64_t changed_voxels = 0;       // against the previous round's labels
  double seconds = 0.0;
  // The longest wait of the views this round took in first: seconds from
  // the moment such a view was stored to the end of this round.
  double latency_s = 0.0;
  // How many voxels could still change: confidence at most 0.99.
  int64_t uncertain_voxels = 0;
  // The segmentation has stopped changing with more views: for the last
  // kStableRounds rounds (this one included) at most 0.2% of the voxels
  // changed label (noisy data leave boundary voxels uncertain, so the
  // uncertain count is reported, not required to vanish). stable_since_projections:
  // the projection count of the first of those rounds (0 while not stable),
  // the point after which more views did not change the result.
  bool stable = false;
  int64_t stable_since_projections = 0;
  bool finite = true;
  // The final round: "warm" (the rounds' state, continued; with
  // final_offline_run also the round before, published first) or "offline"
  // (final_offline_run's run fitted the data better: its labels' residual,
  // a kept fine grid's on the fine grid, below the warm run's); empty
  // otherwise.
  std::string final_kept;
  // The final round's offline run with refinement.automatic: the factor of
  // the grid it tried (1: it stayed on the scan's grid, why in
  // refinement_skipped) and what the fine run measured (grid_refinement: the
  // factor whose labels these are).
  int refinement_tried = 1;
  std::string refinement_skipped;
  // The 2x grid was tried and failed (out of memory, say): the error; the
  // offline run then ran on the scan's grid.
  std::string refinement_failed;
  std::optional<recon::RefinementTest> refinement_test;
  int grid_refinement = 1;
  std::vector<uint8_t> labels;    // [nz][ny][nx], the scan's grid
  std::vector<float> confidence;  // theta of the label, same layout
};

class LiveRefiner {
 public:
  LiveRefiner(storage::ScanHeader header, RefinerOptions options);
  ~LiveRefiner();

  // Adds a view; false (and nothing changes) when its index is already in.
  bool add_view(PreparedView view);
  // The detector the views have (rows x cols after the window, sub-rays per
  // pixel side), set while no view has been added (a window resolved from
  // the first projection); throws std::logic_error after that.
  void set_detector(int64_t rows, int64_t cols, int subrays);
  int64_t view_count() const;
  // Views added since the last round started.
  int64_t pending_views() const;

  // One round over every view present now; final = the end-of-scan round.
  // progress may stop the round early (false). Throws std::runtime_error when
  // there is no view yet or the solver diverged. With final_offline_run the
  // final round's warm run is a round of its own, handed to on_warm_result
  // (to be published) before the offline run starts; the round returned is
  // then the next one, holding the better fit of the two (final_kept) and
  // the offline run's iterations and seconds.
  RoundResult run_round(bool final, const recon::ProgressCallback& progress = {},
                        const std::function<void(const RoundResult&)>& on_warm_result = {});

  // No more views will come: rounds past round_seconds end for the final one.
  void end_of_scan() { scan_ended_ = true; }

  int rounds_done() const { return rounds_; }
  // Whether the views' matrix rows are kept (false once over the budget).
  bool keeps_matrix_rows() const;
  // Loads checkpoint_dir when it holds a checkpoint of this volume and
  // material count; true when one was loaded.
  bool load_checkpoint();

 private:
  struct View;
  // Takes r as the round's state (theta, labels, history, checkpoint) and
  // reports it; t0: when its run started; oldest_new: the latency's origin.
  RoundResult finish_round(const recon::CategoricalResult& r, bool final, int iterations, int64_t projections,
                           std::chrono::steady_clock::time_point t0,
                           std::chrono::steady_clock::time_point oldest_new);
  // A kept fine-grid result of the final offline run on the scan's grid:
  // Theta the block mean, its confidence, the residual of its labels (block
  // majority already) on `problem`, the scan grid's, as dxct reconstruct
  // reports it.
  void on_scan_grid(recon::CategoricalResult& fine, const recon::Problem& problem, int factor) const;
  void save_checkpoint(int64_t projections) const;
  void drop_rows_locked();  // mutex_ held

  storage::ScanHeader header_;
  RefinerOptions options_;
  mutable std::mutex mutex_;
  std::map<int64_t, std::shared_ptr<const View>> views_;
  at::Tensor c_;  // [voxels] float32, sum of the views' (A_j o A_j)^T w_j
  // Each view's matrix rows are traced once, when it arrives, while they fit
  // projector.matrix_budget_bytes (and the projector is automatic or
  // matrix); a round then assembles its projector from them for free.
  bool keep_rows_ = false;
  std::atomic<bool> scan_ended_{false};
  double rows_bytes_ = 0.0;
  int64_t taken_ = 0;  // views present when the last round started
  // Round state (the recon thread only).
  at::Tensor theta_;  // [voxels, materials]
  std::vector<uint8_t> last_labels_;
  int rounds_ = 0;
  // (changed, uncertain, projections) of the recent rounds, newest last.
  struct History {
    int64_t changed, uncertain, projections;
  };
  std::vector<History> history_;
  std::chrono::steady_clock::time_point last_round_start_{};
  int64_t views_in_last_round_ = 0;
};

}  // namespace dxct::pipeline
