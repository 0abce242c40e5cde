#include <atomic>
#include <cmath>
#include <csignal>
#include <stdexcept>
#include <thread>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "acquisition/tcp/tcp_server.h"
#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/outputs.h"
#include "apps/dxct/recon_config.h"
#include "pipeline/live_pipeline.h"
#include "pipeline/store_sink.h"
#include "recon/metrics/metrics.h"
#include "recon/solvers/categorical_solver.h"
#include "storage/atomic_file.h"
#include "storage/tiff_io.h"
#include "web/monitor_server.h"

namespace dxct::apps {

namespace {

namespace fs = std::filesystem;

std::atomic<bool> g_stop{false};

extern "C" void on_stop_signal(int) { g_stop = true; }

// Restores the previous SIGINT/SIGTERM handlers when the command returns.
class StopSignals {
 public:
  StopSignals() {
    g_stop = false;
    int_ = std::signal(SIGINT, on_stop_signal);
    term_ = std::signal(SIGTERM, on_stop_signal);
  }
  ~StopSignals() {
    std::signal(SIGINT, int_);
    std::signal(SIGTERM, term_);
  }

 private:
  void (*int_)(int) = SIG_DFL;
  void (*term_)(int) = SIG_DFL;
};

std::string round_name(int round) { return fmt::format("{:04d}", round); }

// Removes a folder that this run created, when the run fails before it
// stored anything there (a port that cannot be bound): no empty --out is left.
class NewFolderGuard {
 public:
  explicit NewFolderGuard(fs::path folder) : folder_(std::move(folder)) {
    std::error_code ec;
    is_new_ = !fs::exists(folder_, ec) && !ec;
  }
  ~NewFolderGuard() {
    if (!is_new_) return;
    std::error_code ec;
    for (fs::recursive_directory_iterator it(folder_, ec), end; !ec && it != end; it.increment(ec)) {
      if (!it->is_directory(ec)) return;  // something was stored: keep it
    }
    if (!ec) fs::remove_all(folder_, ec);  // not when the folder could not be looked through
  }
  NewFolderGuard(const NewFolderGuard&) = delete;
  NewFolderGuard& operator=(const NewFolderGuard&) = delete;
  void keep() { is_new_ = false; }

 private:
  fs::path folder_;
  bool is_new_ = false;
};

// Writes each round to DIR/rounds/NNNN/ and the final one also to DIR/final/:
// labels.tif, confidence.tif (max_k theta, float32), PNG previews and
// summary.json, each folder replaced as a whole (ResultFolder). Called on the
// recon thread.
class RoundWriter {
 public:
  RoundWriter(fs::path out, std::optional<storage::LabelVolume> truth) : out_(std::move(out)), truth_(std::move(truth)) {
    // A round killed while it was written (a resumed recording) left its
    // staging folder; its number is not written again.
    std::error_code ec;
    for (fs::directory_iterator it(out_ / "rounds", ec), end; !ec && it != end; it.increment(ec)) {
      if (it->is_directory(ec)) remove_stale_staging(it->path());
    }
  }

  void set_scan(const storage::ScanHeader& header) {
    std::lock_guard<std::mutex> lock(mutex_);
    header_ = header;
    if (truth_ && (truth_->nz != header.volume.nz || truth_->ny != header.volume.ny || truth_->nx != header.volume.nx)) {
      spdlog::warn("--truth is {} x {} x {} but the scan's volume is {} x {} x {}; rounds are not scored",
                   truth_->nz, truth_->ny, truth_->nx, header.volume.nz, header.volume.ny, header.volume.nx);
      truth_.reset();
    }
    const size_t materials = header.materials.size();
    const int top = truth_ && !truth_->labels.empty()
                        ? *std::max_element(truth_->labels.begin(), truth_->labels.end())
                        : 0;
    if (static_cast<size_t>(top) >= materials) {
      spdlog::warn("--truth holds label {} but the scan has {} materials (labels 0..{}); rounds are not scored", top,
                   materials, materials - 1);
      truth_.reset();
    }
  }

  const storage::ScanHeader& header() const { return *header_; }

  nlohmann::json write(const pipeline::RoundResult& r) {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto& v = header_->volume;
    const int m = static_cast<int>(header_->materials.size());
    nlohmann::json s{{"method", "categorical"},
                     {"round", r.round},
                     {"final", r.final},
                     {"projections", r.projections},
                     {"iterations", r.iterations},
                     {"seconds", r.seconds},
                     {"residual", r.residual},
                     {"mean_confidence", r.mean_confidence},
                     {"confident_fraction", r.confident_fraction},
                     {"changed_voxels", r.changed_voxels},
                     {"uncertain_voxels", r.uncertain_voxels},
                     {"stable", r.stable},
                     {"stable_since_projections", r.stable_since_projections},
                     {"latency_s", r.latency_s},
                     {"converged", r.finite && r.confident_fraction >= recon::kConvergedFraction}};
    if (r.final) {
      s["final_kept"] = r.final_kept;
      s["grid_refinement"] = r.grid_refinement;
      if (r.refinement_test) s["refinement_test"] = refinement_test_json(*r.refinement_test);
    }
    if (truth_) {
      const auto score = recon::score_segmentation(r.labels, truth_->labels, m);
      s["accuracy"] = score.accuracy;
      s["mean_iou"] = score.mean_iou;
      s["rnmp"] = score.rnmp;
    }
    std::vector<fs::path> folders{out_ / "rounds" / round_name(r.round)};
    if (r.final) folders.push_back(out_ / "final");
    std::vector<cv::Mat> pages;
    for (int64_t k = 0; k < v.nz; ++k) {
      pages.push_back(cv::Mat(static_cast<int>(v.ny), static_cast<int>(v.nx), CV_32F,
                              const_cast<float*>(r.confidence.data()) + k * v.ny * v.nx)
                          .clone());
    }
    for (const auto& folder : folders) {
      ResultFolder result(folder);
      write_labels_tiff(result.staging() / "labels.tif", r.labels, v);
      storage::write_tiff_pages(result.staging() / "confidence.tif", pages);
      s["images"] = write_label_previews(result.staging(), r.labels, v, m);
      storage::write_text_atomic(result.staging() / "summary.json", s.dump(2) + "\n");
      result.commit();
    }
    return s;
  }

 private:
  fs::path out_;
  std::optional<storage::LabelVolume> truth_;
  std::mutex mutex_;
  std::optional<storage::ScanHeader> header_;
};

// Tells the round writer the scan's header before the pipeline sees it.
class HeaderTap final : public pipeline::StoreListener {
 public:
  HeaderTap(pipeline::StoreListener& next, RoundWriter& writer) : next_(next), writer_(writer) {}
  void on_recording(const storage::ScanHeader& header,
                    const std::optional<recon::ProjectionVector>& nominal_view) override {
    writer_.set_scan(header);
    next_.on_recording(header, nominal_view);
  }
  void on_stored(pipeline::StoredFrame frame) override { next_.on_stored(std::move(frame)); }
  void on_ended(int64_t projections) override { next_.on_ended(projections); }

 private:
  pipeline::StoreListener& next_;
  RoundWriter& writer_;
};

web::MonitorRound to_monitor(const pipeline::RoundResult& r, const nlohmann::json& summary,
                             const recon::VolumeGeometry& v, int materials) {
  web::MonitorRound m;
  m.round = r.round;
  m.final = r.final;
  m.projections = r.projections;
  m.iterations = r.iterations;
  m.residual = r.residual;
  m.mean_confidence = r.mean_confidence;
  m.changed_voxels = r.changed_voxels;
  m.uncertain_voxels = r.uncertain_voxels;
  m.stable = r.stable;
  m.stable_since_projections = r.stable_since_projections;
  m.latency_s = r.latency_s;
  if (summary.contains("accuracy")) m.accuracy = summary["accuracy"].get<double>();
  m.seconds = r.seconds;
  m.grid_refinement = r.grid_refinement;
  m.shape = {v.nz, v.ny, v.nx};
  m.materials = materials;
  m.labels = r.labels;
  return m;
}

web::MonitorStatus to_monitor(const pipeline::PipelineStatus& s) {
  web::MonitorStatus m;
  m.frames_received = s.frames_stored;
  m.frames_expected = s.frames_expected;
  m.darks = s.darks;
  m.flats = s.flats;
  m.scan_ended = s.scan_ended;
  m.invalid_pixels = s.invalid_pixels;
  m.frames_deferred = s.frames_deferred;
  m.store_ms = s.store_ms;
  m.preprocess_ms = s.preprocess_ms;
  m.queue_ms = s.queue_ms;
  m.round_ms = s.round_ms;
  return m;
}

}  // namespace

std::pair<std::string, uint16_t> parse_endpoint(const std::string& text, bool allow_port_zero) {
  const size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    throw std::invalid_argument("'" + text + "' is not HOST:PORT (for example 127.0.0.1:5530)");
  }
  const std::string host = text.substr(0, colon), port_text = text.substr(colon + 1);
  size_t used = 0;
  long port = -1;
  try {
    port = std::stol(port_text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != port_text.size() || port < (allow_port_zero ? 0 : 1) || port > 65535) {
    throw std::invalid_argument("port '" + port_text + "' in '" + text + "' is not a number in [" +
                                (allow_port_zero ? "0" : "1") + ", 65535]");
  }
  return {host, static_cast<uint16_t>(port)};
}

void run_live(const LiveCommand& c) {
  const auto [host, port] = parse_endpoint(c.listen, true);
  check_output_folder(c.out);
  if (c.timeout_s && !(std::isfinite(*c.timeout_s) && *c.timeout_s > 0)) {
    throw std::invalid_argument("--timeout must be a positive number of seconds, got " +
                                std::to_string(*c.timeout_s) + "; leave it out to wait forever");
  }
  const ReconConfig config = c.config ? load_recon_config(*c.config) : ReconConfig{};
  require_scan_grid(config, "live");
  std::optional<storage::LabelVolume> truth;
  if (c.truth) truth = storage::read_label_tiff(*c.truth);
  std::error_code ec;
  NewFolderGuard out_guard(c.out);
  fs::create_directories(c.out, ec);
  if (ec) throw std::runtime_error("cannot create --out '" + c.out.string() + "': " + ec.message());

  pipeline::LivePipelineOptions po;
  po.refiner.categorical = categorical_options(config);
  po.refiner.round_iterations = config.live.round_iterations;
  po.refiner.final_iterations = config.live.final_iterations;
  po.refiner.round_seconds = config.live.round_seconds;
  po.refiner.final_offline_run = config.live.final_offline_run;
  po.refiner.refinement = config.refinement;
  po.refiner.refinement.automatic = config.grid_refinement == kAutoGridRefinement;
  po.refiner.projector.kind = recon::parse_projector_kind(config.projector);
  po.refiner.checkpoint_dir = c.out / "checkpoint";
  po.window = config.window;
  po.ray_weights = config.ray_weights;
  RoundWriter writer(c.out, std::move(truth));
  std::unique_ptr<web::MonitorServer> monitor;
  if (c.monitor) {
    const auto [monitor_host, monitor_port] = parse_endpoint(*c.monitor, true);
    web::MonitorOptions mo;
    mo.host = monitor_host;
    mo.port = monitor_port;
    monitor = std::make_unique<web::MonitorServer>(mo);
    monitor->start();
    spdlog::info("monitor on http://{}:{}/", monitor_host, monitor->port());
    if (c.on_monitor_listening) c.on_monitor_listening(monitor->port());
  }
  auto on_status = [&](const pipeline::PipelineStatus& s) {
    if (monitor) monitor->publish_status(to_monitor(s));
  };
  pipeline::LivePipeline live_pipeline(po, [&](const pipeline::RoundResult& r) {
    if (r.final && !r.refinement_skipped.empty()) {
      spdlog::info("grid_refinement auto: the final round stayed on the scan's grid ({})", r.refinement_skipped);
    }
    if (r.final && !r.refinement_failed.empty()) {
      spdlog::warn("grid_refinement auto: the final round's 2x grid failed ({}); its offline run stayed on the "
                   "scan's grid (\"grid_refinement\": 1 skips the attempt)", r.refinement_failed);
    }
    if (r.final && r.refinement_test) log_refinement(*r.refinement_test, po.refiner.refinement, r.refinement_tried);
    const auto s = writer.write(r);
    if (monitor) {
      const auto& h = writer.header();
      monitor->publish_round(to_monitor(r, s, h.volume, static_cast<int>(h.materials.size())));
    }
    spdlog::info("round {}{}: {} projections, {} iterations in {:.2f} s, {} labels changed, {} uncertain, "
                 "confidence {:.3f}{}{}",
                 r.round, r.final ? fmt::format(" (final, {} run kept)", r.final_kept) : "", r.projections, r.iterations, r.seconds,
                 r.changed_voxels, r.uncertain_voxels, r.mean_confidence,
                 r.stable ? fmt::format(", stable since {} projections", r.stable_since_projections) : "",
                 s.contains("accuracy") ? fmt::format(", accuracy {:.2f}%", 100 * s["accuracy"].get<double>()) : "");
  }, on_status);
  HeaderTap tap(live_pipeline, writer);
  pipeline::ScanStoreSink sink(c.out / "scan", &tap);
  if (sink.resume_existing()) {
    spdlog::info("resuming the recording in {} ({} projections stored)", (c.out / "scan").string(),
                 sink.projections_stored());
  }
  acquisition::tcp::TcpServerOptions options;
  options.host = host;
  options.port = port;
  acquisition::tcp::TcpServer server(sink, options);
  server.start();
  out_guard.keep();
  spdlog::info("listening on {}:{}; recording into {}", host, server.port(), (c.out / "scan").string());
  if (c.on_listening) c.on_listening(server.port());

  StopSignals signals;
  bool finished = false;
  const auto started = std::chrono::steady_clock::now();
  auto shut_down = [&] {
    server.stop();         // finishes the frame being written; no more acknowledgements
    live_pipeline.stop();  // a running round returns early and is checkpointed
    if (monitor) monitor->stop();
  };
  try {
    while (!g_stop) {
      // The time allowed for a scan to end; the final round after it may take longer.
      if (!finished && c.timeout_s &&
          std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count() > *c.timeout_s &&
          !sink.wait_for_end(std::chrono::milliseconds(0))) {
        throw std::runtime_error("no scan ended within --timeout " + std::to_string(*c.timeout_s) +
                                 " s; what arrived is kept in " + (c.out / "scan").string());
      }
      if (!finished && live_pipeline.wait_final(std::chrono::milliseconds(200))) {
        finished = true;
        spdlog::info("final result written to {}", (c.out / "final").string());
        if (c.once) break;
      } else if (finished) {
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
    }
  } catch (...) {
    shut_down();
    throw;
  }
  shut_down();
  if (g_stop) spdlog::info("stopped by signal; restart with the same --out to resume");
}

}  // namespace dxct::apps
