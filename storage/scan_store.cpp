#include "storage/scan_store.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::storage {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string frame_name(int64_t index) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06lld.tif", static_cast<long long>(index));
  return name;
}

// The index of a file named by frame_name, if the name is one.
std::optional<int64_t> frame_index(const fs::path& file) {
  const std::string name = file.filename().string();
  if (name.size() != 10 || name.substr(6) != ".tif") return std::nullopt;
  if (!std::all_of(name.begin(), name.begin() + 6, [](unsigned char c) { return std::isdigit(c) != 0; })) {
    return std::nullopt;  // another file, not a frame (notes1.tif)
  }
  return std::stoll(name.substr(0, 6));
}

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  if (a.rows != b.rows || a.cols != b.cols || a.type() != b.type()) return false;
  return cv::norm(a, b, cv::NORM_INF) == 0.0;
}

// Which frame index each page of dark.tif and flat.tif holds.
constexpr const char* kCalibrationListing = "calibration.json";

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

json parse_json(const std::string& text, const std::string& what) {
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    throw ScanError(what + " is not valid JSON: " + e.what());
  }
}

// The header as header.json records it: frames carry their own angles or
// vectors, so the header's are dropped.
json recorded_header_json(const std::string& header_json) {
  json h = parse_json(header_json, "scan header");
  if (!h.is_object() || !h.contains("geometry") || !h["geometry"].is_object()) {
    throw ScanError("scan header needs a geometry object (type, detector), volume and materials");
  }
  h["geometry"].erase("angles_rad");
  h["geometry"].erase("vectors");
  return h;
}

std::string recorded_text(const json& recorded) { return recorded.dump(2) + "\n"; }

}  // namespace

std::string ScanStore::recorded_form(const std::string& header_json) {
  return recorded_text(recorded_header_json(header_json));
}

ScanStore::ScanStore(fs::path folder, const std::string& header_json)
    : folder_(std::move(folder)) {
  const json h = recorded_header_json(header_json);
  std::string kind = "intensity";
  if (h.contains("data") && h["data"].is_object() && h["data"].contains("kind") &&
      h["data"]["kind"].is_string()) {
    kind = h["data"]["kind"].get<std::string>();
  }
  if (kind != "log" && kind != "intensity") {
    throw ScanError("scan header data.kind '" + kind + "' is unknown; use log or intensity");
  }
  // Validate with one placeholder projection at angle 0 (vectors if the
  // header gives no detector spacing: then frames must carry vectors).
  json check = h;
  has_circular_ = check["geometry"].contains("detector") && check["geometry"]["detector"].is_object() &&
                  check["geometry"]["detector"].contains("spacing_mm");
  if (has_circular_) {
    check["geometry"]["angles_rad"] = json::array({0.0});
  } else {
    const bool three_d = check["geometry"].value("type", "") == "parallel3d" ||
                         check["geometry"].value("type", "") == "cone3d";
    check["geometry"].erase("source_origin_mm");
    check["geometry"].erase("origin_detector_mm");
    check["geometry"]["vectors"] =
        three_d ? json::array({json::array({0, -1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 1})})
                : json::array({json::array({0, -1, 0, 0, 1, 0})});
  }
  check["data"] = kind == "log" ? json{{"kind", "log"}, {"projections", "projections"}}
                                : json{{"kind", "intensity"},
                                       {"projections", "projections"},
                                       {"flat", "flat.tif"},
                                       {"dark", "dark.tif"}};
  // The sender's saturation limit is kept (and checked) with the header;
  // the file names are the store's own.
  if (h.contains("data") && h["data"].is_object() && h["data"].contains("saturation_counts")) {
    check["data"]["saturation_counts"] = h["data"]["saturation_counts"];
  }
  check.erase("truth");
  header_ = parse_scan_header(check);
  header_.geometry.vectors.clear();
  if (has_circular_) {
    // The reader's own parameters: view_at expands a frame's angle exactly
    // as reading scan.json's angles_rad back does.
    circular_ = *header_.circular;
    circular_.angles_rad.clear();
    json geometry = check["geometry"];
    geometry.erase("angles_rad");
    circular_geometry_ = geometry.dump();
  }
  header_.circular.reset();

  header_text_ = recorded_text(h);
  std::error_code ec;
  fs::create_directories(folder_ / "projections", ec);
  if (!ec) fs::create_directories(folder_ / "pending", ec);
  if (ec) {
    throw ScanError("cannot create the scan store '" + folder_.string() + "': " + ec.message() +
                    "; check that --out is writable");
  }
  const fs::path header_path = folder_ / "header.json";
  if (fs::exists(header_path)) {
    if (parse_json(read_text(header_path), header_path.string()) != h) {
      throw ScanError("'" + folder_.string() +
                      "' already holds a recording of a different scan; use another --out");
    }
    resume();
  } else {
    write_text_atomic(header_path, header_text_);
  }
}

std::optional<recon::ProjectionVector> ScanStore::nominal_view() const {
  if (!has_circular_) return std::nullopt;
  return view_at(0.0);
}

recon::ProjectionVector ScanStore::view_at(double angle_rad) const {
  recon::CircularGeometry c = circular_;
  c.angles_rad = {angle_rad};
  return recon::expand(c).vectors.front();
}

void ScanStore::resume() {
  // A recorder killed mid-write leaves its temporary behind; a reader of the
  // folder of projections would take it for a frame.
  remove_stale_temporaries(folder_);
  remove_stale_temporaries(folder_ / "projections");
  std::map<int64_t, fs::path> pending;
  for (const auto& entry : fs::directory_iterator(folder_ / "pending")) {
    if (const auto index = frame_index(entry.path())) {
      pending[*index] = entry.path();
    } else {
      fs::remove(entry.path());
    }
  }
  const fs::path scan_json = folder_ / "scan.json";
  std::vector<recon::ProjectionVector> vectors;
  std::vector<int64_t> listed;  // data.projection_indices
  std::vector<double> angles;   // geometry.angles_rad, when recorded by angle
  if (fs::exists(scan_json)) {
    const json recorded_json = parse_json(read_text(scan_json), scan_json.string());
    const ScanHeader recorded = parse_scan_header(recorded_json);
    vectors = recorded.geometry.vectors;
    listed = recorded.projection_indices;
    if (has_circular_ && recorded_json.at("geometry").contains("angles_rad")) {
      angles = recorded_json.at("geometry").at("angles_rad").get<std::vector<double>>();
    }
  }
  std::vector<int64_t> indices;
  for (const auto& entry : fs::directory_iterator(folder_ / "projections")) {
    if (const auto index = frame_index(entry.path())) indices.push_back(*index);
  }
  std::sort(indices.begin(), indices.end());
  if (!listed.empty()) {
    // scan.json names each listed frame: a listed frame still pending was
    // being moved into place (finish it); anything not listed was not
    // acknowledged (drop it; the sender resends it).
    for (size_t k = 0; k < listed.size(); ++k) {
      const int64_t index = listed[k];
      if (!std::binary_search(indices.begin(), indices.end(), index)) {
        const auto in_flight = pending.find(index);
        if (in_flight == pending.end()) {
          throw ScanError("the scan store '" + folder_.string() + "' is inconsistent: scan.json lists projection " +
                          std::to_string(index) + " but neither projections/ nor pending/ holds it; record into "
                          "another --out");
        }
        rename_durably(in_flight->second, projection_file(index));
        pending.erase(in_flight);
      }
      projections_[index] = vectors[k];
      if (k < angles.size()) angles_[index] = angles[k];
    }
    for (const auto& [index, file] : pending) fs::remove(file);
    for (const int64_t index : indices) {
      if (projections_.count(index) == 0) fs::remove(projection_file(index));
    }
    load_calibration();
    return;
  }
  // Stores written before data.projection_indices existed listed one frame
  // at a time:
  // A frame goes to pending/ (synced), then scan.json lists it, then it
  // moves to projections/ (store_projection). So scan.json lists either the
  // stored files or those plus the one pending frame of a store killed
  // between the last two steps, whose move is then finished here. Any other
  // pending file is not listed (nor acknowledged) and goes; the sender
  // resends it.
  if (vectors.size() == indices.size() + 1) {
    const auto in_flight = std::find_if(pending.begin(), pending.end(), [&](const auto& p) {
      return !std::binary_search(indices.begin(), indices.end(), p.first);
    });
    if (in_flight != pending.end()) {
      rename_durably(in_flight->second, folder_ / "projections" / frame_name(in_flight->first));
      indices.insert(std::upper_bound(indices.begin(), indices.end(), in_flight->first), in_flight->first);
      pending.erase(in_flight);
    }
  }
  for (const auto& [index, file] : pending) fs::remove(file);
  if (vectors.size() > indices.size()) {
    throw ScanError("the scan store '" + folder_.string() + "' is inconsistent: scan.json lists " +
                    std::to_string(vectors.size()) + " projections but projections/ holds " +
                    std::to_string(indices.size()) + "; record into another --out");
  }
  // Stores written before pending/ existed wrote the file first: a file
  // beyond scan.json's list (a crash between the two) is dropped.
  for (size_t k = 0; k < indices.size(); ++k) {
    if (k < vectors.size()) {
      projections_[indices[k]] = vectors[k];
    } else {
      fs::remove(folder_ / "projections" / frame_name(indices[k]));
    }
  }
  load_calibration();
}

void ScanStore::load_calibration() {
  // calibration.json names each page's frame index; a store written before
  // it existed wrote its pages in index order from 0.
  json indices = json::object();
  const fs::path listing = folder_ / kCalibrationListing;
  if (fs::exists(listing)) indices = parse_json(read_text(listing), listing.string());
  auto load = [&](const char* file, const char* key, Calibration& c) {
    if (!fs::exists(folder_ / file)) return;
    const auto pages = read_tiff_pages(folder_ / file);
    std::vector<int64_t> listed;
    if (indices.contains(key)) {
      try {
        listed = indices.at(key).get<std::vector<int64_t>>();
      } catch (const json::exception& e) {
        throw ScanError("'" + listing.string() + "' is damaged (" + e.what() + "); record into another --out");
      }
    } else {
      for (size_t k = 0; k < pages.size(); ++k) listed.push_back(static_cast<int64_t>(k));
    }
    // The listing is written before the pages: an index beyond them is a
    // frame whose write did not finish, and a page beyond the listing one
    // whose write failed late (its folder sync): neither was acknowledged,
    // and the next write of the file leaves it out.
    for (size_t k = 0; k < std::min(pages.size(), listed.size()); ++k) {
      c.frames[listed[k]] = pages[k];
      c.order.push_back(listed[k]);
    }
  };
  load("dark.tif", "dark", darks_);
  load("flat.tif", "flat", flats_);
  ended_ = fs::exists(folder_ / "end.json");
}

cv::Mat ScanStore::read_projection(int64_t index) const {
  if (projections_.count(index) == 0) {
    throw ScanError("projection " + std::to_string(index) + " is not stored in '" + folder_.string() + "'");
  }
  return read_projection_file(projection_file(index));
}

fs::path ScanStore::projection_file(int64_t index) const { return folder_ / "projections" / frame_name(index); }

cv::Mat ScanStore::read_projection_file(const fs::path& file) {
  auto pages = read_tiff_pages(file);
  if (pages.size() != 1) throw ScanError("projection file '" + file.string() + "' must have one page");
  return pages[0];
}

void ScanStore::mark_ended() {
  if (ended_) return;
  json end{{"projections", projection_count()}, {"darks", dark_count()}, {"flats", flat_count()}};
  write_text_atomic(folder_ / "end.json", end.dump(2) + "\n");
  ended_ = true;
}

std::optional<std::string> ScanStore::recorded_header(const fs::path& folder) {
  const fs::path path = folder / "header.json";
  if (!fs::exists(path)) return std::nullopt;
  return read_text(path);
}

void ScanStore::check_pixels(const cv::Mat& pixels, const char* what) const {
  if (pixels.rows != header_.geometry.rows || pixels.cols != header_.geometry.cols) {
    throw ScanError(std::string(what) + " frame is " + std::to_string(pixels.rows) + " x " +
                    std::to_string(pixels.cols) + " but the detector is " +
                    std::to_string(header_.geometry.rows) + " x " +
                    std::to_string(header_.geometry.cols));
  }
  if (pixels.type() != CV_16U && pixels.type() != CV_32F) {
    throw ScanError(std::string(what) + " frame must be uint16 or float32");
  }
  if (header_.data_kind == "log" && pixels.type() != CV_32F) {
    throw ScanError("log (optical depth) scans take float32 projections");
  }
}

bool ScanStore::complete() const {
  if (projections_.empty()) return false;
  return header_.data_kind == "log" || (!darks_.frames.empty() && !flats_.frames.empty());
}

void ScanStore::write_scan_json() {
  // Also before dark and flat frames exist (the folder is then not yet a
  // readable scan): scan.json is where the projections' geometry is kept.
  if (projections_.empty()) return;
  // Every projection by its angle: the header's circular geometry and
  // angles_rad (expanded on reading exactly as view_at did). Otherwise one
  // vector per projection.
  const bool by_angle = has_circular_ && angles_.size() == projections_.size();
  ScanHeader h = header_;
  h.geometry.vectors.clear();
  h.projection_indices.clear();
  json angles = json::array();
  for (const auto& [index, vector] : projections_) {
    if (by_angle) {
      angles.push_back(angles_.at(index));
    } else {
      h.geometry.vectors.push_back(vector);
    }
    h.projection_indices.push_back(index);
  }
  h.projections = "projections";
  if (h.data_kind == "intensity") {
    h.flat = "flat.tif";
    h.dark = "dark.tif";
  }
  json scan = to_json(h);
  if (by_angle) {
    scan["geometry"] = json::parse(circular_geometry_);
    scan["geometry"]["angles_rad"] = std::move(angles);
  }
  write_text_atomic(folder_ / "scan.json", scan.dump(2) + "\n");
}

ScanStore::Stored ScanStore::store_projection(int64_t index, std::optional<double> angle_rad,
                                              std::optional<recon::ProjectionVector> vector,
                                              const cv::Mat& pixels) {
  const auto projection = begin_projection(index, angle_rad, vector, pixels);
  if (!projection) return Stored::duplicate;
  write_pending(*projection, pixels);
  finish_projection(*projection);
  return Stored::added;
}

std::optional<ScanStore::PendingProjection> ScanStore::begin_projection(
    int64_t index, std::optional<double> angle_rad, std::optional<recon::ProjectionVector> vector,
    const cv::Mat& pixels) {
  if (index < 0 || index > 999999) throw ScanError("projection index must be in [0, 999999]");
  if (angle_rad.has_value() == vector.has_value()) {
    throw ScanError("a projection needs exactly one of an angle or a geometry vector");
  }
  check_pixels(pixels, "projection");
  recon::ProjectionVector v{};
  if (angle_rad) {
    if (!has_circular_) {
      throw ScanError("projection " + std::to_string(index) +
                      " gives an angle but the scan header has no detector.spacing_mm "
                      "(and source distances for fan/cone); send geometry vectors instead");
    }
    v = view_at(*angle_rad);
  } else {
    v = *vector;
    if (recon::is_2d(header_.geometry.type)) v[11] = 1.0;
  }
  const fs::path file = projection_file(index);
  const fs::path pending = folder_ / "pending" / frame_name(index);
  const auto it = projections_.find(index);
  if (it != projections_.end()) {
    // Listed but still pending: the last move failed (the frame was not
    // acknowledged); finish it now, so the resend is answered.
    if (!fs::exists(file) && fs::exists(pending)) rename_durably(pending, file);
    const auto stored = read_tiff_pages(file);
    if (it->second == v && stored.size() == 1 && same_pixels(stored[0], pixels)) {
      if (unsynced_.count(index) > 0) {  // its move was not synced: now it is, or this throws again
        sync_file(folder_ / "projections");
        unsynced_.clear();
      }
      return std::nullopt;
    }
    throw ScanError("projection " + std::to_string(index) +
                    " was already stored with different data or geometry");
  }
  return PendingProjection{index, v, angle_rad, pending};
}

void ScanStore::write_pending(const PendingProjection& projection, const cv::Mat& pixels) {
  // Synced under pending/, listed in scan.json, then moved into place: a
  // crash at any point leaves a state that resume() reads without guessing
  // which file a listed geometry belongs to (out-of-order frames).
  try {
    write_tiff_pages_in_place(projection.pending, {pixels});
    sync_file(projection.pending.parent_path());
  } catch (...) {
    abandon_projection(projection);
    throw;
  }
}

void ScanStore::abandon_projection(const PendingProjection& projection) {
  std::error_code ignored;
  fs::remove(projection.pending, ignored);
}

void ScanStore::finish_projection(const PendingProjection& projection) {
  const std::vector<std::string> failed = finish_projections({projection});
  if (!failed.front().empty()) throw ScanError(failed.front());
}

std::vector<std::string> ScanStore::finish_projections(const std::vector<PendingProjection>& batch) {
  for (const auto& p : batch) {
    projections_[p.index] = p.vector;
    if (p.angle_rad) angles_[p.index] = *p.angle_rad;
  }
  try {
    write_scan_json();
  } catch (...) {
    // Not acknowledged. The pending files stay: scan.json may list them
    // after all (its folder sync failed after the rename), and resume()
    // moves a listed one in and drops an unlisted one.
    for (const auto& p : batch) {
      projections_.erase(p.index);
      angles_.erase(p.index);
    }
    throw;
  }
  std::vector<std::string> failed(batch.size());
  bool moved = false;
  for (size_t k = 0; k < batch.size(); ++k) {
    std::error_code ec;
    fs::rename(batch[k].pending, projection_file(batch[k].index), ec);
    if (ec) {
      failed[k] = "cannot move projection " + std::to_string(batch[k].index) + " into '" +
                  (folder_ / "projections").string() + "': " + ec.message();
    }
    moved = moved || !ec;
  }
  // One sync of the folder makes every move survive a power cut. Where it
  // fails the moved frames are in place but not yet durable: not to be
  // acknowledged, and a resend syncs again (begin_projection).
  if (moved) {
    try {
      sync_file(folder_ / "projections");
    } catch (const std::exception& e) {
      for (size_t k = 0; k < batch.size(); ++k) {
        if (!failed[k].empty()) continue;
        unsynced_.insert(batch[k].index);
        failed[k] = "projection " + std::to_string(batch[k].index) + " is in '" + (folder_ / "projections").string() +
                    "' but could not be synced to disk (" + e.what() + "); resend it";
      }
    }
  }
  return failed;
}

ScanStore::Stored ScanStore::store_calibration(Calibration& c, int64_t index, const cv::Mat& pixels,
                                               const char* file) {
  if (header_.data_kind == "log") {
    throw ScanError(std::string("a log (optical depth) scan takes no ") +
                    (std::string(file) == "dark.tif" ? "dark" : "flat") + " frames");
  }
  check_pixels(pixels, file);
  // All frames of a kind share one pixel type (the first one's).
  cv::Mat converted;
  pixels.convertTo(converted, c.frames.empty() ? pixels.type() : c.frames.begin()->second.type());
  const auto it = c.frames.find(index);
  if (it != c.frames.end()) {
    if (same_pixels(it->second, converted)) return Stored::duplicate;
    throw ScanError(std::string(file) + " frame " + std::to_string(index) +
                    " was already stored with different data");
  }
  // Pages in the order the frames came, and their indices listed first: a
  // kill between the two leaves an index without a page, which a restart
  // drops (load_calibration).
  Calibration next = c;
  next.frames[index] = converted.clone();
  next.order.push_back(index);
  json listing{{"dark", (&c == &darks_ ? next : darks_).order}, {"flat", (&c == &flats_ ? next : flats_).order}};
  write_text_atomic(folder_ / kCalibrationListing, listing.dump() + "\n");
  std::vector<cv::Mat> pages;
  for (const int64_t i : next.order) pages.push_back(next.frames.at(i));
  write_tiff_pages(folder_ / file, pages);
  c = std::move(next);
  write_scan_json();
  return Stored::added;
}

ScanStore::Stored ScanStore::store_dark(int64_t index, const cv::Mat& pixels) {
  return store_calibration(darks_, index, pixels, "dark.tif");
}

ScanStore::Stored ScanStore::store_flat(int64_t index, const cv::Mat& pixels) {
  return store_calibration(flats_, index, pixels, "flat.tif");
}

}  // namespace dxct::storage
