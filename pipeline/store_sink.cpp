#include "pipeline/store_sink.h"

#include <cstring>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

namespace dxct::pipeline {

namespace protocol = acquisition::protocol;
using acquisition::tcp::ConnectionInfo;
using acquisition::tcp::SinkResult;

ScanStoreSink::ScanStoreSink(std::filesystem::path scan_folder, StoreListener* listener, int writers)
    : folder_(std::move(scan_folder)), listener_(listener) {
  if (writers < 1) throw std::invalid_argument("the scan store needs at least 1 writer thread");
  for (int k = 0; k < writers; ++k) writers_.emplace_back([this] { writer_loop(); });
}

ScanStoreSink::~ScanStoreSink() {
  {
    std::lock_guard<std::mutex> lock(jobs_mutex_);
    closing_ = true;
  }
  jobs_cv_.notify_all();
  for (auto& t : writers_) t.join();
}

void ScanStoreSink::writer_loop() {
  for (;;) {
    Job job;
    {
      std::unique_lock<std::mutex> lock(jobs_mutex_);
      jobs_cv_.wait(lock, [&] { return closing_ || !jobs_.empty(); });
      if (jobs_.empty()) return;  // closing, every job done
      job = std::move(jobs_.front());
      jobs_.pop_front();
    }
    job.done(store_projection(job.projection));
    {
      std::lock_guard<std::mutex> lock(jobs_mutex_);
      --unfinished_;
    }
    idle_cv_.notify_all();
  }
}

void ScanStoreSink::open_store(const std::string& header_json) {
  store_.emplace(folder_, header_json);
  header_json_ = header_json;
  ended_ = store_->ended();
  if (!listener_) return;
  listener_->on_recording(store_->header(), store_->nominal_view());
  const auto now = Clock::now();
  auto tell = [&](StoredKind kind, int64_t index, const cv::Mat& pixels, recon::ProjectionVector v) {
    StoredFrame f;
    f.kind = kind;
    f.index = index;
    f.vector = v;
    f.pixels = pixels;
    if (kind == StoredKind::projection) f.file = store_->projection_file(index);
    f.received = f.stored = now;
    listener_->on_stored(std::move(f));
  };
  for (const auto& [index, pixels] : store_->darks()) tell(StoredKind::dark, index, pixels, {});
  for (const auto& [index, pixels] : store_->flats()) tell(StoredKind::flat, index, pixels, {});
  for (const auto& [index, vector] : store_->projections()) {
    tell(StoredKind::projection, index, store_->read_projection(index), vector);
  }
  if (ended_) {
    listener_->on_ended(store_->projection_count());
    ended_cv_.notify_all();
  }
}

bool ScanStoreSink::resume_existing() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (store_) return true;
  const auto header = storage::ScanStore::recorded_header(folder_);
  if (!header) return false;
  open_store(*header);
  return true;
}

SinkResult ScanStoreSink::on_scan_header(const ConnectionInfo&, const protocol::ScanHeaderMessage& header) {
  std::lock_guard<std::mutex> lock(mutex_);
  try {
    if (store_) {
      // A sender that reconnected sends the header again: the same one is fine.
      const nlohmann::json recorded = nlohmann::json::parse(header_json_);
      const nlohmann::json incoming = nlohmann::json::parse(header.json);
      if (incoming == recorded) return SinkResult::stored();
      const nlohmann::json patch = nlohmann::json::diff(recorded, incoming);
      const std::string where = patch.empty() ? "" : patch[0].value("path", "");
      return SinkResult::refused("a different scan is already being recorded in '" + folder_.string() +
                                 "' (its header differs at '" + where +
                                 "'); let that scan end, or record this one with another --out");
    }
    open_store(header.json);
    return SinkResult::stored();
  } catch (const std::exception& e) {
    return SinkResult::refused(e.what());
  }
}

ScanStoreSink::Projection ScanStoreSink::copy_projection(const protocol::FrameMessage& frame) {
  Projection p;
  p.received = Clock::now();
  p.index = frame.index;
  p.angle_rad = frame.angle_rad;
  if (frame.geometry_vector) {
    recon::ProjectionVector v{};
    std::copy(frame.geometry_vector->begin(), frame.geometry_vector->end(), v.begin());
    p.vector = v;
  }
  p.pixels = copy_pixels(frame);
  return p;
}

cv::Mat ScanStoreSink::copy_pixels(const protocol::FrameMessage& frame) {
  const int type = frame.dtype == protocol::PixelType::uint16 ? CV_16U : CV_32F;
  cv::Mat pixels(static_cast<int>(frame.rows), static_cast<int>(frame.cols), type);
  std::memcpy(pixels.data, frame.pixels.data(), frame.pixels.size());
  return pixels;
}

void ScanStoreSink::on_frame_async(const ConnectionInfo& from, const protocol::FrameMessage& frame,
                                   Completion done) {
  if (frame.kind != protocol::FrameKind::projection) {
    done(on_frame(from, frame));
    return;
  }
  Job job;
  try {
    job.projection = copy_projection(frame);
  } catch (const std::exception& e) {
    done(SinkResult::refused(std::string("projection could not be buffered: ") + e.what()));
    return;
  }
  {
    std::unique_lock<std::mutex> lock(jobs_mutex_);
    if (closing_) {
      lock.unlock();
      done(SinkResult::refused("the scan store is closing; resend the frame to the next server"));
      return;
    }
    job.done = std::move(done);
    jobs_.push_back(std::move(job));
    ++unfinished_;
  }
  jobs_cv_.notify_one();
}

SinkResult ScanStoreSink::store_projection(const Projection& projection) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!store_) return SinkResult::refused("a frame arrived before the scan header");
  try {
    writing_cv_.wait(lock, [&] { return writing_.count(projection.index) == 0; });
    const auto pending =
        store_->begin_projection(projection.index, projection.angle_rad, projection.vector, projection.pixels);
    if (!pending) return SinkResult::stored();  // a duplicate
    writing_.insert(projection.index);
    struct Done {  // the index is free again however this ends (under the lock)
      ScanStoreSink& sink;
      std::unique_lock<std::mutex>& lock;
      int64_t index;
      ~Done() {
        if (!lock.owns_lock()) lock.lock();
        sink.writing_.erase(index);
        sink.writing_cv_.notify_all();
      }
    } writing_done{*this, lock, projection.index};
    lock.unlock();
    storage::ScanStore::write_pending(*pending, projection.pixels);  // the slow part, in parallel
    Listing listing;
    listing.projection = *pending;
    {
      std::lock_guard<std::mutex> queued(listing_mutex_);
      to_list_.push_back(&listing);
    }
    lock.lock();
    if (!listing.done) list_written(lock);
    if (!listing.error.empty()) return SinkResult::refused(listing.error);
    StoredFrame stored;
    stored.kind = StoredKind::projection;
    stored.index = projection.index;
    stored.pixels = projection.pixels;
    stored.received = projection.received;
    stored.vector = pending->vector;
    stored.file = store_->projection_file(projection.index);
    stored.stored = Clock::now();
    if (listener_) listener_->on_stored(std::move(stored));
    return SinkResult::stored();
  } catch (const std::exception& e) {
    return SinkResult::refused(e.what());
  }
}

void ScanStoreSink::list_written(std::unique_lock<std::mutex>&) {
  std::vector<Listing*> batch;
  {
    std::lock_guard<std::mutex> queued(listing_mutex_);
    batch.swap(to_list_);
  }
  std::vector<std::string> failed;
  try {
    std::vector<storage::ScanStore::PendingProjection> projections;
    for (const auto& l : batch) projections.push_back(l->projection);
    failed = store_->finish_projections(projections);
  } catch (const std::exception& e) {
    failed.assign(batch.size(), std::string("projection not listed in scan.json: ") + e.what());
  } catch (...) {
    failed.assign(batch.size(), "projection not listed in scan.json");
  }
  for (size_t k = 0; k < batch.size(); ++k) {
    batch[k]->error = failed[k];
    batch[k]->done = true;
  }
}

SinkResult ScanStoreSink::on_frame(const ConnectionInfo&, const protocol::FrameMessage& frame) {
  if (frame.kind == protocol::FrameKind::projection) return store_projection(copy_projection(frame));
  const auto received = Clock::now();
  std::lock_guard<std::mutex> lock(mutex_);
  if (!store_) return SinkResult::refused("a frame arrived before the scan header");
  try {
    const cv::Mat pixels = copy_pixels(frame);
    using Stored = storage::ScanStore::Stored;
    StoredFrame stored;
    stored.index = frame.index;
    stored.pixels = pixels;
    stored.received = received;
    const bool dark = frame.kind == protocol::FrameKind::dark;
    stored.kind = dark ? StoredKind::dark : StoredKind::flat;
    const Stored what = dark ? store_->store_dark(frame.index, pixels) : store_->store_flat(frame.index, pixels);
    stored.stored = Clock::now();
    if (listener_ && what == Stored::added) listener_->on_stored(std::move(stored));
    return SinkResult::stored();
  } catch (const std::exception& e) {
    return SinkResult::refused(e.what());
  }
}

SinkResult ScanStoreSink::on_end_of_scan(const ConnectionInfo&, const protocol::EndOfScanMessage& end) {
  {
    // Frames of other connections still being stored count too (the
    // network thread waits here until the writers are idle).
    std::unique_lock<std::mutex> jobs(jobs_mutex_);
    idle_cv_.wait(jobs, [&] { return unfinished_ == 0; });
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (!store_) return SinkResult::refused("end of scan before the scan header");
  if (store_->projection_count() < end.projection_count || store_->dark_count() < end.dark_count ||
      store_->flat_count() < end.flat_count) {
    return SinkResult::refused("end of scan announces " + std::to_string(end.projection_count) +
                               " projections, " + std::to_string(end.dark_count) + " darks and " +
                               std::to_string(end.flat_count) + " flats but " +
                               std::to_string(store_->projection_count()) + ", " +
                               std::to_string(store_->dark_count()) + " and " +
                               std::to_string(store_->flat_count()) + " are stored; resend the missing frames");
  }
  if (!store_->complete()) return SinkResult::refused("the recorded scan is incomplete (dark/flat frames missing)");
  if (ended_) return SinkResult::stored();  // resent after a reconnect
  try {
    store_->mark_ended();
  } catch (const std::exception& e) {
    return SinkResult::refused(e.what());
  }
  if (listener_) listener_->on_ended(store_->projection_count());
  ended_ = true;
  ended_cv_.notify_all();
  return SinkResult::stored();
}

bool ScanStoreSink::wait_for_end(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  return ended_cv_.wait_for(lock, timeout, [&] { return ended_; });
}

int64_t ScanStoreSink::projections_stored() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return store_ ? store_->projection_count() : 0;
}

}  // namespace dxct::pipeline
