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
  try {
    ended_ = store_->ended();
    if (!listener_) return;
    listener_->on_recording(store_->header(), store_->nominal_view());
    const auto now = Clock::now();
    for (const auto& [index, pixels] : store_->darks()) tell(StoredKind::dark, index, pixels, now);
    for (const auto& [index, pixels] : store_->flats()) tell(StoredKind::flat, index, pixels, now);
    for (const auto& [index, vector] : store_->projections()) {
      tell(StoredKind::projection, index, store_->read_projection(index), now);
    }
    if (ended_) {
      listener_->on_ended(store_->projection_count());
      ended_cv_.notify_all();
    }
  } catch (const std::exception& e) {
    // The recording is on disk but the pipeline could not take it: every
    // later message gets this reason (a restart with the cause fixed
    // resumes it).
    store_.reset();
    told_.clear();
    ended_ = false;
    open_error_ = std::string("the recording in '") + folder_.string() + "' could not start: " + e.what() +
                  "; fix that and restart dxct live with the same --out to resume it";
    throw;
  }
}

void ScanStoreSink::tell(StoredKind kind, int64_t index, const cv::Mat& pixels, Clock::time_point received) {
  StoredFrame f;
  f.kind = kind;
  f.index = index;
  f.pixels = pixels;
  if (kind == StoredKind::projection) {
    f.vector = store_->projections().at(index);
    f.file = store_->projection_file(index);
  }
  f.received = received;
  f.stored = Clock::now();
  told_.insert({kind, index});
  listener_->on_stored(std::move(f));
}

SinkResult ScanStoreSink::not_open(const char* before_header) const {
  return SinkResult::refused(open_error_.empty() ? before_header : open_error_);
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
  if (!open_error_.empty()) return SinkResult::refused(open_error_);
  try {
    if (store_) {
      // A sender that reconnected sends the header again: the same one is
      // fine, compared as the store records it (also after a restart).
      const nlohmann::json recorded = nlohmann::json::parse(store_->header_text());
      const nlohmann::json incoming = nlohmann::json::parse(storage::ScanStore::recorded_form(header.json));
      if (incoming == recorded) return SinkResult::stored();
      const nlohmann::json patch = nlohmann::json::diff(recorded, incoming);
      const std::string where = patch.empty() ? "" : patch[0].value("path", "");
      if (ended_) {
        return SinkResult::refused("'" + folder_.string() + "' holds a scan that has ended (this header differs at '" +
                                   where + "'); record this one with another --out");
      }
      return SinkResult::refused("a different scan is already being recorded in '" + folder_.string() +
                                 "' (its header differs at '" + where +
                                 "'); let that scan end, or record this one with another --out");
    }
    open_store(header.json);
    return SinkResult::stored();
  } catch (const std::exception& e) {
    return SinkResult::refused(open_error_.empty() ? e.what() : open_error_);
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
      done(SinkResult::retry_later("the scan store is closing; resend the frame to the next server"));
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
  if (!store_) return not_open();
  try {
    writing_cv_.wait(lock, [&] { return writing_.count(projection.index) == 0; });
    const auto pending =
        store_->begin_projection(projection.index, projection.angle_rad, projection.vector, projection.pixels);
    if (!pending) {  // a duplicate; passed on if it was stored but refused before (its move failed)
      if (listener_ && told_.count({StoredKind::projection, projection.index}) == 0) {
        tell(StoredKind::projection, projection.index, projection.pixels, projection.received);
      }
      return SinkResult::stored();
    }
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
    if (listener_) tell(StoredKind::projection, projection.index, projection.pixels, projection.received);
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
  if (!store_) return not_open();
  try {
    const bool dark = frame.kind == protocol::FrameKind::dark;
    const int64_t index = frame.index;
    const cv::Mat pixels = copy_pixels(frame);
    dark ? store_->store_dark(index, pixels) : store_->store_flat(index, pixels);
    // Also a duplicate that was stored but refused before (its listing failed).
    const StoredKind kind = dark ? StoredKind::dark : StoredKind::flat;
    if (listener_ && told_.count({kind, index}) == 0) {
      tell(kind, index, (dark ? store_->darks() : store_->flats()).at(index), received);
    }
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
  if (!store_) return not_open("end of scan before the scan header");
  // The counts name indices 0..count-1 (docs/protocol.md). A frame counts
  // once it is stored and handed to the pipeline (a frame stored but refused
  // is not, until its resend). At most the stored frames plus 10 indices are
  // looked at, whatever the counts announced.
  std::string missing;
  auto check = [&](const char* what, StoredKind kind, uint32_t count, const auto& stored) {
    auto done = [&](int64_t i) {
      return stored.count(i) > 0 && (listener_ == nullptr || told_.count({kind, i}) > 0);
    };
    int64_t present = 0;
    for (auto it = stored.begin(); it != stored.end() && it->first < count; ++it) present += done(it->first) ? 1 : 0;
    const int64_t absent = static_cast<int64_t>(count) - present;
    if (absent == 0) return;
    std::string list;
    int64_t named = 0;
    for (int64_t i = 0; i < count && named < 10; ++i) {
      if (!done(i)) list += (named++ ? ", " : "") + std::to_string(i);
    }
    if (absent > named) list += " and " + std::to_string(absent - named) + " more";
    missing += std::string(missing.empty() ? "" : "; ") + what + " " + list;
  };
  check("projections", StoredKind::projection, end.projection_count, store_->projections());
  check("darks", StoredKind::dark, end.dark_count, store_->darks());
  check("flats", StoredKind::flat, end.flat_count, store_->flats());
  if (!missing.empty()) {
    return SinkResult::refused("end of scan announces " + std::to_string(end.projection_count) + " projections, " +
                               std::to_string(end.dark_count) + " darks and " + std::to_string(end.flat_count) +
                               " flats (indices from 0), but these are not stored: " + missing +
                               "; resend the missing frames");
  }
  if (!store_->complete()) {
    return SinkResult::refused(store_->projection_count() == 0
                                   ? "end of scan with no projection stored; send at least one projection"
                                   : "end of scan of intensity data without a dark and a flat frame; send at least "
                                     "one of each (or declare data.kind \"log\" in the scan header)");
  }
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
