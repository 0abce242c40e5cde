// The scan store: a scan folder (docs/scan_format.md) recorded frame by
// frame as a live scan arrives, so that a live scan re-runs offline and a
// crash loses nothing that was acknowledged.
//
//   DIR/header.json            the scan header as received (geometry type,
//                              detector, volume, materials, data.kind)
//   DIR/projections/NNNNNN.tif one single-page TIFF per projection (by index)
//   DIR/pending/NNNNNN.tif     a projection on its way in (see below)
//   DIR/dark.tif, DIR/flat.tif all dark / flat frames, one page each, in
//                              the order they came
//   DIR/calibration.json       each page's frame index ({"dark": [...],
//                              "flat": [...]}), written before the pages
//   DIR/end.json               written when the scan has ended
//   DIR/scan.json              rewritten with every stored projection: their
//                              angles (while every frame came with one) or
//                              geometry vectors, and their indices, in index
//                              order; a complete scan folder at every
//                              moment once one projection (and, for
//                              intensity data, a dark and a flat) is stored
//
// A projection is written and synced as pending/NNNNNN.tif, then scan.json
// lists its geometry, then it moves to projections/: after a crash at any
// step a restart knows which file each listed geometry belongs to
// (scan.json's data.projection_indices), also when frames came out of order (a frame listed but still pending is moved in, a
// pending frame not listed is dropped: it was not acknowledged). If only the
// last move fails, store_projection throws (no acknowledgement) and a resend
// of the frame finishes the move.
//
// Every file is written atomically and synced before store_* returns, so a
// frame is on disk before it is acknowledged. Storing the same frame again
// is a no-op when identical and an error when it differs. Opening a folder
// that already holds a recording resumes it. Not thread-safe: one writer,
// except that the pending files of several projections may be written at
// once (begin_projection / write_pending / finish_projection; the ingest
// stage does, pipeline/store_sink.h), then listed and moved in batches;
// scan.json's data.projection_indices tells a restart which listed frames
// are still pending.
// Tests: tests/storage/test_scan_store.cpp.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "storage/scan_folder.h"

namespace dxct::storage {

class ScanStore {
 public:
  // header_json: the scan.json content a scanner sends (geometry with type,
  // detector and, for angles, spacing and source distances; volume;
  // materials; optional data.kind, default "intensity"). Throws ScanError
  // naming the problem. When DIR already holds a recording with the same
  // header, it is resumed; a different header is refused.
  ScanStore(std::filesystem::path folder, const std::string& header_json);

  enum class Stored { added, duplicate };

  // pixels: [rows x cols] CV_16U (intensity) or CV_32F (log or intensity).
  // Exactly one of angle_rad / vector gives the projection's geometry.
  Stored store_projection(int64_t index, std::optional<double> angle_rad,
                          std::optional<recon::ProjectionVector> vector, const cv::Mat& pixels);

  // store_projection in three steps, so that the slow one (writing and
  // syncing the pixels) can run for several projections at once:
  // begin_projection checks the frame and answers a duplicate (nullopt: an
  // identical frame is stored; a different one throws); write_pending (any
  // thread, touches no ScanStore state) writes and syncs pending/NNNNNN.tif;
  // finish_projection lists it in scan.json and moves it into place. The
  // caller serializes begin and finish (one thread or a lock) and never has
  // the same index between begin and finish twice; abandon_projection after
  // a failed write_pending removes the pending file.
  struct PendingProjection {
    int64_t index = 0;
    recon::ProjectionVector vector{};
    std::optional<double> angle_rad;  // when the frame gave an angle
    std::filesystem::path pending;    // pending/NNNNNN.tif
  };
  std::optional<PendingProjection> begin_projection(int64_t index, std::optional<double> angle_rad,
                                                    std::optional<recon::ProjectionVector> vector,
                                                    const cv::Mat& pixels);
  static void write_pending(const PendingProjection& projection, const cv::Mat& pixels);
  void finish_projection(const PendingProjection& projection);
  // finish_projection for several at once: one scan.json write and one
  // folder sync for the batch (the writers' group commit). Throws when the
  // listing fails (none to be acknowledged; the pending files stay for
  // resume() to sort out, and a resend rewrites them); else
  // per projection an empty string or why its move failed (listed but still
  // pending, not to be acknowledged: a resend finishes the move).
  std::vector<std::string> finish_projections(const std::vector<PendingProjection>& batch);
  static void abandon_projection(const PendingProjection& projection);
  Stored store_dark(int64_t index, const cv::Mat& pixels);
  Stored store_flat(int64_t index, const cv::Mat& pixels);

  const std::filesystem::path& folder() const { return folder_; }
  int64_t projection_count() const { return static_cast<int64_t>(projections_.size()); }
  int64_t dark_count() const { return static_cast<int64_t>(darks_.frames.size()); }
  int64_t flat_count() const { return static_cast<int64_t>(flats_.frames.size()); }
  // True once the folder is a readable scan (a projection, and for
  // intensity data at least one dark and one flat).
  bool complete() const;
  const ScanHeader& header() const { return header_; }
  // header.json's text (recorded_form of the header given).
  const std::string& header_text() const { return header_text_; }
  // The geometry of a projection at angle 0 when the header gives a circular
  // geometry (frames may then carry angles); empty when frames carry vectors.
  std::optional<recon::ProjectionVector> nominal_view() const;

  // The recorded frames (a restarted pipeline feeds them in again).
  const std::map<int64_t, cv::Mat>& darks() const { return darks_.frames; }
  const std::map<int64_t, cv::Mat>& flats() const { return flats_.frames; }
  const std::map<int64_t, recon::ProjectionVector>& projections() const { return projections_; }
  // The stored pixels of projection `index` (as received); throws ScanError.
  cv::Mat read_projection(int64_t index) const;
  // Where projection `index` is (or will be) stored, and reading such a file
  // (any thread: the file is complete once stored).
  std::filesystem::path projection_file(int64_t index) const;
  static cv::Mat read_projection_file(const std::filesystem::path& file);

  // The end of the scan, recorded in DIR/end.json (atomic) so that a restart
  // knows the recording is complete even when no sender comes back.
  void mark_ended();
  bool ended() const { return ended_; }

  // The header.json text of a recording in `folder`, if it holds one.
  static std::optional<std::string> recorded_header(const std::filesystem::path& folder);
  // A scan header as header.json records it (without the geometry's
  // angles_rad / vectors: frames carry their own), so that a resent header
  // compares with a recorded one. Throws ScanError.
  static std::string recorded_form(const std::string& header_json);

 private:
  void check_pixels(const cv::Mat& pixels, const char* what) const;
  // The header's circular geometry at one angle (has_circular_ only).
  recon::ProjectionVector view_at(double angle_rad) const;
  void write_scan_json();
  struct Calibration {
    std::map<int64_t, cv::Mat> frames;  // by index
    std::vector<int64_t> order;         // the pages' indices, in the order the frames came
  };
  Stored store_calibration(Calibration& c, int64_t index, const cv::Mat& pixels, const char* file);
  void resume();
  void load_calibration();

  std::filesystem::path folder_;
  std::string header_text_;
  ScanHeader header_;              // geometry.vectors = stored projections
  recon::CircularGeometry circular_;  // to expand angles
  bool has_circular_ = false;
  // The header's geometry object as JSON text (has_circular_ only):
  // scan.json's geometry, with the projections' angles_rad added, while
  // every stored projection came with an angle: one number per projection
  // in a file that each batch of frames rewrites (docs/live.md, "Storage").
  std::string circular_geometry_;
  bool ended_ = false;
  std::map<int64_t, recon::ProjectionVector> projections_;
  std::map<int64_t, double> angles_;  // of the projections that came with one
  Calibration darks_, flats_;
  // Projections moved into projections/ whose folder sync failed (not
  // acknowledged): a resend syncs it.
  std::set<int64_t> unsynced_;
};

}  // namespace dxct::storage
