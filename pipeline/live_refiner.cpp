#include "pipeline/live_refiner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <stdexcept>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include "recon/geometry/label_grid.h"
#include "recon/projector/view_rows_projector.h"
#include "storage/atomic_file.h"

namespace dxct::pipeline {

namespace fs = std::filesystem;

struct LiveRefiner::View {
  recon::ProjectionVector vector{};
  std::chrono::steady_clock::time_point stored{};
  at::Tensor tau, weights;  // [rows * cols] float32
  std::shared_ptr<const recon::MatrixRows> rows;  // null when not kept
};

void RefinerOptions::validate() const {
  categorical.validate();
  if (round_iterations < 1) throw std::invalid_argument("live.round_iterations must be >= 1");
  if (final_iterations < 0) throw std::invalid_argument("live.final_iterations must be >= 0");
  if (!(round_seconds >= 0)) throw std::invalid_argument("live.round_seconds must be >= 0 (0: no limit)");
  if (final_offline_run && refinement.automatic) {
    if (refinement.start != "continue") {
      throw std::invalid_argument("refinement.start \"" + refinement.start + "\": the live final round's "
                                  "grid_refinement \"auto\" continues the scan grid's run; set refinement.start "
                                  "to \"continue\" or grid_refinement to 1");
    }
    refinement.validate();
  }
}

LiveRefiner::LiveRefiner(storage::ScanHeader header, RefinerOptions options)
    : header_(std::move(header)), options_(std::move(options)) {
  options_.validate();
  header_.volume.validate();
  if (header_.materials.size() < 2) throw std::invalid_argument("a scan needs at least two materials");
  // Warm-started rounds need no SIRT start; the first round makes its own.
  c_ = at::zeros({header_.volume.voxel_count()}, at::kFloat);
  keep_rows_ = options_.projector.kind == recon::ProjectorKind::automatic ||
               options_.projector.kind == recon::ProjectorKind::matrix;
}

LiveRefiner::~LiveRefiner() = default;

void LiveRefiner::set_detector(int64_t rows, int64_t cols, int subrays) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!views_.empty()) throw std::logic_error("the live refiner's detector changes only before its first view");
  header_.geometry.rows = rows;
  header_.geometry.cols = cols;
  header_.geometry.subrays = subrays;
}

bool LiveRefiner::add_view(PreparedView view) {
  const int64_t pixels = header_.geometry.rows * header_.geometry.cols;
  if (static_cast<int64_t>(view.tau.size()) != pixels || static_cast<int64_t>(view.weights.size()) != pixels) {
    throw std::invalid_argument("view " + std::to_string(view.index) + " has " +
                                std::to_string(view.tau.size()) + " values, the detector " +
                                std::to_string(pixels));
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (views_.count(view.index)) return false;
  }
  auto v = std::make_shared<View>();
  v->vector = view.vector;
  v->stored = view.stored;
  v->tau = at::from_blob(view.tau.data(), {pixels}, at::kFloat).clone();
  v->weights = at::from_blob(view.weights.data(), {pixels}, at::kFloat).clone();
  // This view's share of c = (A o A)^T w: one single-view back projection,
  // with its matrix rows when they are kept.
  recon::ProjectionGeometry g = header_.geometry;  // type, detector, sub-rays
  g.vectors = {view.vector};
  bool keep;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    // Never trace rows that could not fit (a large 3D view alone can need
    // gigabytes): the estimate is an upper bound, 8 bytes per nonzero.
    if (keep_rows_ && options_.projector.kind == recon::ProjectorKind::automatic &&
        rows_bytes_ + 8.0 * recon::estimate_matrix_nonzeros(g, header_.volume) >
            options_.projector.matrix_budget_bytes) {
      drop_rows_locked();
    }
    keep = keep_rows_;
  }
  at::Tensor share;
  if (keep) {
    v->rows = recon::trace_view_rows(g, 0, header_.volume);
    share = recon::ViewRowsProjector(g, header_.volume, {v->rows}).back_squared(v->weights).reshape({-1});
  } else {
    recon::ProjectorOptions po;
    po.kind = recon::ProjectorKind::ray;
    share = recon::make_projector(g, header_.volume, po)->back_squared(v->weights).reshape({-1});
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (views_.count(view.index)) return false;
  if (v->rows) {
    rows_bytes_ += v->rows->bytes();
    if (!keep_rows_) v->rows.reset();  // given up meanwhile
  }
  views_.emplace(view.index, std::move(v));
  c_.add_(share);
  return true;
}

void LiveRefiner::drop_rows_locked() {
  // Over the budget: the rounds project matrix-free from now on.
  keep_rows_ = false;
  for (auto& [index, other] : views_) {
    if (!other->rows) continue;
    auto plain = std::make_shared<View>(*other);
    plain->rows.reset();
    other = std::move(plain);
  }
}

bool LiveRefiner::keeps_matrix_rows() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return keep_rows_;
}

int64_t LiveRefiner::view_count() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int64_t>(views_.size());
}

int64_t LiveRefiner::pending_views() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return static_cast<int64_t>(views_.size()) - taken_;
}

RoundResult LiveRefiner::run_round(bool final, const recon::ProgressCallback& progress,
                                   const std::function<void(const RoundResult&)>& on_warm_result) {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::shared_ptr<const View>> views;
  at::Tensor c;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [index, v] : views_) views.push_back(v);
    c = c_.clone();
    taken_ = static_cast<int64_t>(views.size());
  }
  // The views this round takes in for the first time: stored after the
  // previous round started (views are kept by index, so by stored time).
  std::chrono::steady_clock::time_point oldest_new = std::chrono::steady_clock::time_point::max();
  for (const auto& v : views) {
    if (v->stored > last_round_start_ || rounds_ == 0) oldest_new = std::min(oldest_new, v->stored);
  }
  last_round_start_ = t0;
  const int64_t new_views = static_cast<int64_t>(views.size()) - views_in_last_round_;
  views_in_last_round_ = static_cast<int64_t>(views.size());
  if (views.empty()) throw std::runtime_error("no projection has been received yet");

  recon::ProjectionGeometry g = header_.geometry;  // type, detector, sub-rays
  g.vectors.clear();
  std::vector<at::Tensor> taus, weights;
  for (const auto& v : views) {
    g.vectors.push_back(v->vector);
    taus.push_back(v->tau);
    weights.push_back(v->weights);
  }
  std::vector<std::shared_ptr<const recon::MatrixRows>> rows;
  for (const auto& v : views) {
    if (v->rows) rows.push_back(v->rows);
  }
  std::unique_ptr<recon::Projector> projector;
  if (rows.size() == views.size()) {
    projector = std::make_unique<recon::ViewRowsProjector>(g, header_.volume, std::move(rows));
  } else {
    recon::ProjectorOptions po = options_.projector;
    if (po.kind == recon::ProjectorKind::automatic) po.kind = recon::ProjectorKind::ray;  // over the budget
    projector = recon::make_projector(g, header_.volume, po);
  }
  recon::Problem problem;
  problem.projector = projector.get();
  problem.tau = at::cat(taus);
  problem.weights = at::cat(weights);
  problem.squared_backprojection = c;
  for (const auto& m : header_.materials) problem.mu_per_mm.push_back(m.mu_per_mm);

  recon::CategoricalOptions co = options_.categorical;
  co.iterations = final ? options_.final_iterations : options_.round_iterations;
  // A round is short and warm-started: not converging is its normal state,
  // not a sign that the prior is too strong (the offline run may back off).
  co.tv_backoffs = 0;
  if (theta_.defined()) co.init = recon::InitKind::uniform;  // replaced by the warm start
  // The first round starts from SIRT unless told otherwise: the automatic
  // start's TVR-DART run would hold up the first published round.
  if (co.init == recon::InitKind::automatic) co.init = recon::InitKind::sirt;
  recon::CategoricalSolver solver(problem, co);
  if (theta_.defined()) {
    // The evidence changed by the share of views that are new: soften the
    // warm start by as much (towards uniform), so that voxels made
    // confident by the first few views can still move. A round that adds
    // one view to many keeps its state almost as it was.
    const double share = static_cast<double>(new_views) / static_cast<double>(views.size());
    const double fresh = std::min(0.5, share);
    const double m = static_cast<double>(header_.materials.size());
    solver.set_theta(theta_ * (1.0 - fresh) + fresh / m);
  }
  // Cut a round short when it has run round_seconds and new views (or the
  // final round) wait.
  const bool may_cut = !final && options_.round_seconds > 0;
  const bool offline_run = final && options_.final_offline_run;
  // The offline run's grid: 2 with refinement.automatic where it can
  // (recon::auto_refinement_factor), its fine steps at most
  // refinement.iterations.
  std::string skipped;
  const int factor = offline_run && options_.refinement.automatic
                         ? recon::auto_refinement_factor(header_.volume, options_.categorical, &skipped)
                         : 1;
  const int offline_iterations =
      offline_run ? options_.categorical.iterations + (factor > 1 ? options_.refinement.iterations : 0) : 0;
  bool stopped = false;  // progress returned false
  recon::CategoricalResult r = solver.run([&](int it, int of) {
    if (progress && !progress(it, of + offline_iterations)) {
      stopped = true;
      return false;
    }
    return !(may_cut && std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() >
                            options_.round_seconds &&
             (scan_ended_ || pending_views() > 0));
  });
  if (!r.finite) {
    throw std::runtime_error("the categorical solver diverged (NaN/inf) in round " +
                             std::to_string(rounds_ + 1) +
                             "; lower categorical.learning_rate in the config");
  }
  const int64_t projections = static_cast<int64_t>(views.size());
  if (!offline_run || stopped) {
    RoundResult out = finish_round(r, final, r.iterations, projections, t0, oldest_new);
    if (final) out.final_kept = "warm";
    return out;
  }
  // The warm run is published as an ordinary round while the offline run of
  // the same views (RefinerOptions::final_offline_run) makes the final one.
  const RoundResult warm = finish_round(r, false, r.iterations, projections, t0, oldest_new);
  if (on_warm_result) on_warm_result(warm);
  const auto t_offline = std::chrono::steady_clock::now();
  const auto offline_progress = [&](int it, int of) {
    return !progress || progress(co.iterations + it, co.iterations + of);
  };
  recon::CategoricalResult o;
  std::optional<recon::RefinementTest> test;
  std::string failed;
  if (factor > 1) {
    try {
      recon::ProjectorOptions po = options_.projector;
      const auto fine_projector = recon::make_projector(g, recon::refined_volume(header_.volume, factor), po);
      const recon::Problem fine = recon::on_projector(problem, *fine_projector);
      test.emplace();
      o = recon::run_categorical_refined(problem, fine, factor, options_.categorical, options_.refinement,
                                         offline_progress, &*test);
    } catch (const std::exception& e) {
      // Out of memory for the fine grid's projector, say: the final round
      // stays on the scan's grid rather than losing the result.
      failed = e.what();
      test.reset();
    }
  }
  if (factor == 1 || !failed.empty()) {
    o = recon::CategoricalSolver(problem, options_.categorical).run(offline_progress);
  }
  // Which labels fit the data better: a kept fine grid's on the fine grid
  // (its residual until on_scan_grid), the others on the scan's.
  const bool kept_fine = test && test->kept;
  const bool better = o.finite && o.residual < r.residual;
  if (better && kept_fine) on_scan_grid(o, problem, factor);
  RoundResult out = finish_round(better ? o : r, true, o.iterations, projections, t_offline, oldest_new);
  out.final_kept = better ? "offline" : "warm";
  out.refinement_tried = factor;
  out.refinement_skipped = skipped;
  out.refinement_failed = failed;
  out.refinement_test = test;
  out.grid_refinement = better && kept_fine ? factor : 1;
  return out;
}

void LiveRefiner::on_scan_grid(recon::CategoricalResult& fine, const recon::Problem& problem, int factor) const {
  fine.theta = recon::block_mean_theta(fine.theta, header_.volume, factor);
  fine.residual = recon::labels_residual(problem, fine.labels);
}

RoundResult LiveRefiner::finish_round(const recon::CategoricalResult& r, bool final, int iterations,
                                      int64_t projections, std::chrono::steady_clock::time_point t0,
                                      std::chrono::steady_clock::time_point oldest_new) {
  theta_ = r.theta;
  ++rounds_;

  RoundResult out;
  out.round = rounds_;
  out.final = final;
  out.projections = projections;
  out.iterations = iterations;
  out.residual = r.residual;
  const at::Tensor labels = r.labels.reshape({-1}).contiguous();
  out.labels.assign(labels.data_ptr<uint8_t>(), labels.data_ptr<uint8_t>() + labels.numel());
  // The confidence in each published label: theta_{i, label_i}, max_k theta_ik
  // where the labels are Theta's argmax; a kept fine grid's block labels
  // (majority) can differ from its block mean's argmax.
  const at::Tensor conf = r.theta.gather(1, labels.to(at::kLong).reshape({-1, 1})).reshape({-1}).contiguous();
  out.confidence.assign(conf.data_ptr<float>(), conf.data_ptr<float>() + conf.numel());
  out.mean_confidence = conf.mean().item<double>();
  out.confident_fraction = (conf > recon::kConfidentProbability).to(at::kFloat).mean().item<double>();
  if (last_labels_.size() == out.labels.size()) {
    for (size_t i = 0; i < out.labels.size(); ++i) out.changed_voxels += out.labels[i] != last_labels_[i];
  } else {
    out.changed_voxels = static_cast<int64_t>(out.labels.size());
  }
  last_labels_ = out.labels;
  out.uncertain_voxels = (conf <= recon::kConfidentProbability).sum().item<int64_t>();
  history_.push_back({out.changed_voxels, out.uncertain_voxels, out.projections});
  if (history_.size() > static_cast<size_t>(kStableRounds)) history_.erase(history_.begin());
  const double n = static_cast<double>(out.labels.size());
  out.stable = history_.size() == static_cast<size_t>(kStableRounds) &&
               std::all_of(history_.begin(), history_.end(), [&](const History& h) {
                 return static_cast<double>(h.changed) <= 2e-3 * n;
               });
  if (out.stable) out.stable_since_projections = history_.front().projections;
  if (!options_.checkpoint_dir.empty()) save_checkpoint(out.projections);
  const auto t1 = std::chrono::steady_clock::now();
  out.seconds = std::chrono::duration<double>(t1 - t0).count();
  if (oldest_new != std::chrono::steady_clock::time_point::max() &&
      oldest_new.time_since_epoch().count() != 0) {
    out.latency_s = std::chrono::duration<double>(t1 - oldest_new).count();
  }
  return out;
}

void LiveRefiner::save_checkpoint(int64_t projections) const {
  fs::create_directories(options_.checkpoint_dir);
  const at::Tensor theta = theta_.contiguous();
  storage::write_atomic(options_.checkpoint_dir / "theta.f32", [&](const fs::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    out.write(reinterpret_cast<const char*>(theta.data_ptr<float>()),
              static_cast<std::streamsize>(theta.numel() * sizeof(float)));
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
  });
  const nlohmann::json state{{"round", rounds_},
                             {"projections", projections},
                             {"voxels", theta.size(0)},
                             {"materials", theta.size(1)}};
  storage::write_text_atomic(options_.checkpoint_dir / "checkpoint.json", state.dump(2) + "\n");
}

bool LiveRefiner::load_checkpoint() {
  if (options_.checkpoint_dir.empty()) return false;
  const fs::path state_path = options_.checkpoint_dir / "checkpoint.json";
  const fs::path theta_path = options_.checkpoint_dir / "theta.f32";
  if (!fs::exists(state_path) || !fs::exists(theta_path)) return false;
  nlohmann::json state;
  try {
    std::ifstream in(state_path);
    state = nlohmann::json::parse(in);
  } catch (const std::exception&) {
    return false;  // written atomically, so only a foreign file gets here
  }
  const int64_t n = header_.volume.voxel_count();
  const int64_t m = static_cast<int64_t>(header_.materials.size());
  if (state.value("voxels", int64_t{-1}) != n || state.value("materials", int64_t{-1}) != m) return false;
  if (static_cast<int64_t>(fs::file_size(theta_path)) != n * m * static_cast<int64_t>(sizeof(float))) return false;
  at::Tensor theta = at::empty({n, m}, at::kFloat);
  std::ifstream in(theta_path, std::ios::binary);
  in.read(reinterpret_cast<char*>(theta.data_ptr<float>()), static_cast<std::streamsize>(n * m * sizeof(float)));
  if (!in || !at::isfinite(theta).all().item<bool>()) return false;
  theta_ = theta;
  rounds_ = state.value("round", 0);
  const at::Tensor labels = theta.argmax(1).to(at::kByte).contiguous();
  last_labels_.assign(labels.data_ptr<uint8_t>(), labels.data_ptr<uint8_t>() + labels.numel());
  return true;
}

}  // namespace dxct::pipeline
