#include "pipeline/live_pipeline.h"

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <stdexcept>

#include <spdlog/spdlog.h>
#include <tbb/concurrent_queue.h>

#include "storage/scan_store.h"

namespace dxct::pipeline {

namespace {

// Acquisition before reconstruction: the stage threads (and the TBB and
// OpenMP workers they start) run under SCHED_IDLE, on CPU time that the
// storage stage leaves over, so that on a busy machine the scanner is not
// held back; where SCHED_IDLE is refused, 10 nice levels lower. Best effort.
// dxct_ingest_bench 200 DIR --pipeline --bin 8, seven rounds interleaved
// with the nice-only build: 150-208 against 129-195 MB/s, higher in each.
void lower_this_thread_priority() {
  sched_param idle{};
  idle.sched_priority = 0;
  if (::pthread_setschedparam(::pthread_self(), SCHED_IDLE, &idle) == 0) return;
  errno = 0;
  const int now = ::getpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)));
  if (errno == 0) ::setpriority(PRIO_PROCESS, static_cast<id_t>(::syscall(SYS_gettid)), std::min(19, now + 10));
}

void log_bin(const preprocessing::DetectorWindow& window, const char* from) {
  if (window.bin <= 1) {
    spdlog::info("preprocessing.bin auto: views not binned ({})", from);
    return;
  }
  spdlog::info("preprocessing.bin auto: views binned {} to 1 per axis for the live refinement ({}), {} rays per "
               "binned pixel side (preprocessing.subrays; \"bin\": 1 keeps every pixel)",
               window.bin, from, preprocessing::resolved_subrays(window));
}

double ms_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace

struct LivePipeline::Item {
  bool end = false;
  StoredFrame frame;
};

struct LivePipeline::Queue {
  tbb::concurrent_bounded_queue<Item> items;
};

LivePipeline::LivePipeline(LivePipelineOptions options, RoundHandler on_round, StatusHandler on_status)
    : options_(std::move(options)),
      on_round_(std::move(on_round)),
      on_status_(std::move(on_status)),
      queue_(std::make_unique<Queue>()) {
  options_.refiner.validate();
  if (options_.queue_capacity < 1) throw std::invalid_argument("the frame queue needs a capacity >= 1");
  queue_->items.set_capacity(static_cast<std::ptrdiff_t>(options_.queue_capacity));
}

LivePipeline::~LivePipeline() { stop(); }

void LivePipeline::on_recording(const storage::ScanHeader& header,
                                const std::optional<recon::ProjectionVector>& nominal_view) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (refiner_) throw std::logic_error("the live pipeline serves one recording");
  preprocessing::DetectorWindow start = options_.window;
  if (options_.window.is_auto()) {
    std::vector<recon::ProjectionVector> views = header.geometry.vectors;
    if (views.empty() && nominal_view) views.push_back(*nominal_view);
    if (views.empty()) {
      // The frames bring their vectors: the first one decides, as the
      // recorded vectors do for `dxct reconstruct`. Until then (darks and
      // flats) the window holds the crop alone.
      unresolved_bin_ = header;
      start.bin = 1;
      spdlog::info("preprocessing.bin auto: the scan header has no circular geometry; the first projection's "
                   "geometry sets the binning");
    } else {
      options_.window = preprocessing::resolved_window(options_.window, header.geometry.type, header.geometry.rows,
                                                       header.geometry.cols, views, header.volume);
      start = options_.window;
      log_bin(options_.window, "the scan header's geometry");
    }
  }
  preprocessing::CorrectionOptions co;
  co.saturation_counts = header.saturation_counts;
  co.ray_weights = options_.ray_weights;
  preprocessor_ = std::make_unique<ViewPreprocessor>(header.data_kind, header.geometry.rows,
                                                     header.geometry.cols, co, start);
  storage::ScanHeader windowed = header;
  const auto size = preprocessing::windowed_size(start, header.geometry.rows, header.geometry.cols);
  windowed.geometry.rows = size.rows;
  windowed.geometry.cols = size.cols;
  windowed.geometry.subrays = preprocessing::resolved_subrays(start);
  refiner_ = std::make_unique<LiveRefiner>(windowed, options_.refiner);
  if (refiner_->load_checkpoint()) {
    spdlog::info("resuming the refinement from the checkpoint of round {}", refiner_->rounds_done());
    status_.rounds = refiner_->rounds_done();
  }
  preprocess_thread_ = std::thread([this] { preprocess_loop(); });
  recon_thread_ = std::thread([this] { recon_loop(); });
}

void LivePipeline::on_stored(StoredFrame frame) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!refiner_) throw std::logic_error("a frame was stored before the recording started");
    switch (frame.kind) {
      case StoredKind::dark:
        ++status_.darks;
        break;
      case StoredKind::flat:
        ++status_.flats;
        break;
      case StoredKind::projection:
        ++status_.frames_stored;
        break;
    }
    status_.store_ms = ms_between(frame.received, frame.stored);
  }
  publish_status();
  if (stopping_) return;
  Item item;
  item.frame = std::move(frame);
  // A projection never holds back the sender (and so the scanner): when the
  // queue is full it is deferred, without its pixels, and read back from its
  // file once the queue has drained. Calibration frames (few, first) and
  // frames without a file wait for room.
  if (item.frame.kind != StoredKind::projection || item.frame.file.empty()) {
    push(std::move(item));  // blocks while full
    return;
  }
  if (queue_->items.try_push(item)) return;
  item.frame.pixels.release();
  std::lock_guard<std::mutex> lock(mutex_);
  deferred_.push_back(std::move(item.frame));
  ++status_.frames_deferred;
}

void LivePipeline::on_ended(int64_t projections) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!refiner_) throw std::logic_error("the scan ended before the recording started");
    status_.scan_ended = true;
    status_.frames_expected = projections;
  }
  publish_status();
  Item item;
  item.end = true;
  if (!stopping_) push(std::move(item));
}

void LivePipeline::push(Item item) {
  try {
    queue_->items.push(std::move(item));
  } catch (const tbb::user_abort&) {
    // The pipeline stopped (or failed) meanwhile: the frame is stored, and a
    // failure surfaces from wait_final().
  }
}

void LivePipeline::stop() {
  stopping_ = true;
  queue_->items.abort();
  cv_.notify_all();
  if (preprocess_thread_.joinable()) {
    while (!preprocess_exited_) {
      queue_->items.abort();
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    preprocess_thread_.join();
  }
  if (recon_thread_.joinable()) recon_thread_.join();
}

bool LivePipeline::wait_final(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return status_.final_done || error_ != nullptr; });
  if (error_) std::rethrow_exception(error_);
  return status_.final_done;
}

preprocessing::DetectorWindow LivePipeline::window() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return options_.window;
}

PipelineStatus LivePipeline::status() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return status_;
}

void LivePipeline::fail(std::exception_ptr error) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!error_) error_ = error;
  }
  stopping_ = true;
  queue_->items.abort();
  cv_.notify_all();
}

void LivePipeline::publish_status() {
  if (!on_status_) return;
  on_status_(status());
}

std::optional<StoredFrame> LivePipeline::take_deferred() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (deferred_.empty()) return std::nullopt;
  StoredFrame f = std::move(deferred_.front());
  deferred_.pop_front();
  return f;
}

void LivePipeline::preprocess_loop() {
  struct Exited {
    std::atomic<bool>& flag;
    ~Exited() { flag = true; }
  } exited{preprocess_exited_};
  lower_this_thread_priority();
  try {
    bool end_seen = false;  // the end waits for the deferred frames
    while (!stopping_) {
      // Queued frames first; when the queue is empty, the deferred ones
      // (read back from the store), then the end.
      Item item;
      bool have = queue_->items.try_pop(item);
      if (!have) {
        if (auto deferred = take_deferred()) {
          item.frame = std::move(*deferred);
          item.frame.pixels = storage::ScanStore::read_projection_file(item.frame.file);
          have = true;
        } else if (end_seen) {
          end_seen = false;
          std::lock_guard<std::mutex> lock(mutex_);
          preprocessed_end_ = true;
          refiner_->end_of_scan();
          cv_.notify_all();
          continue;
        }
      }
      if (!have) {
        try {
          queue_->items.pop(item);  // a deferral needs a full queue, so none is missed
        } catch (const tbb::user_abort&) {
          break;
        }
      }
      if (item.end) {
        end_seen = true;
        continue;
      }
      const auto t0 = Clock::now();
      if (unresolved_bin_ && item.frame.kind == StoredKind::projection) resolve_bin_from(item.frame.vector);
      std::vector<PreparedView> views = preprocessor_->take(item.frame);
      int64_t invalid = 0, added = 0;
      Clock::time_point oldest = Clock::time_point::max();
      for (auto& v : views) {
        invalid += v.invalid.total();
        oldest = std::min(oldest, v.stored);
        added += refiner_->add_view(std::move(v)) ? 1 : 0;
      }
      {
        std::lock_guard<std::mutex> lock(mutex_);
        if (added > 0 && !oldest_pending_) oldest_pending_ = oldest;
        status_.views_prepared += added;
        status_.invalid_pixels += invalid;
        if (!views.empty()) status_.preprocess_ms = ms_between(t0, Clock::now());
        cv_.notify_all();
      }
      if (!views.empty()) publish_status();
    }
  } catch (...) {
    fail(std::current_exception());
  }
}

void LivePipeline::resolve_bin_from(const recon::ProjectionVector& view) {
  const storage::ScanHeader& h = *unresolved_bin_;
  const preprocessing::DetectorWindow w =
      preprocessing::resolved_window(options_.window, h.geometry.type, h.geometry.rows, h.geometry.cols, {view},
                                     h.volume);
  preprocessor_->set_window(w);
  const auto size = preprocessing::windowed_size(w, h.geometry.rows, h.geometry.cols);
  refiner_->set_detector(size.rows, size.cols, preprocessing::resolved_subrays(w));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    options_.window = w;
  }
  unresolved_bin_.reset();
  log_bin(w, "the first projection's geometry");
}

void LivePipeline::recon_loop() {
  lower_this_thread_priority();
  try {
    while (!stopping_) {
      bool final = false;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait_for(lock, std::chrono::milliseconds(200), [&] {
          return stopping_ || preprocessed_end_ || refiner_->pending_views() > 0;
        });
        if (stopping_) break;
        // Views still waiting at the end of the scan get an ordinary round
        // first (cut short after round_seconds), so that they are published
        // as soon as the others; then the final round.
        final = preprocessed_end_ && refiner_->pending_views() == 0;
        if (!final && refiner_->pending_views() == 0) continue;
      }
      if (refiner_->view_count() == 0) {
        if (final) throw std::runtime_error("the scan ended without a single projection");
        continue;
      }
      {
        std::lock_guard<std::mutex> lock(mutex_);
        if (oldest_pending_) status_.queue_ms = ms_between(*oldest_pending_, Clock::now());
        oldest_pending_.reset();
      }
      const auto publish = [this](const RoundResult& round) {
        std::lock_guard<std::mutex> lock(mutex_);
        status_.rounds = round.round;
        status_.round_ms = 1000.0 * round.seconds;
      };
      RoundResult r = refiner_->run_round(
          final, [this](int, int) { return !stopping_.load(); },
          [&](const RoundResult& warm) {  // the final round's warm run, before its offline run
            publish(warm);
            on_round_(warm);
            publish_status();
          });
      if (stopping_) r.final = false;  // cut short: not the final result
      publish(r);
      on_round_(r);  // written before wait_final() can return
      if (r.final) {
        {
          std::lock_guard<std::mutex> lock(mutex_);
          status_.final_done = true;
        }
        publish_status();
        cv_.notify_all();
        break;
      }
      publish_status();
    }
  } catch (...) {
    fail(std::current_exception());
  }
}

}  // namespace dxct::pipeline
