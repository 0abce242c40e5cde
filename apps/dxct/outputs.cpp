#include "apps/dxct/outputs.h"

#include <signal.h>
#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::apps {

cv::Mat colourize_labels(const cv::Mat& labels, int material_count) {
  // A qualitative palette (BGR); label 0 (background) is black.
  static const cv::Vec3b kPalette[] = {
      {0, 0, 0},       {180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},
      {189, 103, 148}, {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188},
      {207, 190, 23}};
  cv::Mat out(labels.rows, labels.cols, CV_8UC3);
  for (int i = 0; i < labels.rows; ++i)
    for (int j = 0; j < labels.cols; ++j) {
      const int l = labels.at<uint8_t>(i, j);
      out.at<cv::Vec3b>(i, j) =
          l < 11 ? kPalette[l] : cv::Vec3b(static_cast<uint8_t>(255 * l / std::max(1, material_count)), 255, 255);
    }
  const int scale = std::max(1, 256 / std::max(labels.rows, labels.cols));
  if (scale > 1) cv::resize(out, out, cv::Size(), scale, scale, cv::INTER_NEAREST);
  return out;
}

namespace {

void write_png(const std::filesystem::path& path, const cv::Mat& image) {
  storage::write_atomic(path, [&](const std::filesystem::path& tmp) {
    if (!cv::imwrite(tmp.string(), image)) throw std::runtime_error("PNG encoder failed");
  });
}

}  // namespace

void write_labels_tiff(const std::filesystem::path& path, const std::vector<uint8_t>& labels,
                       const recon::VolumeGeometry& v) {
  storage::write_label_tiff(path, labels, v.nz, v.ny, v.nx);
}

namespace {

namespace fs = std::filesystem;

constexpr const char* kSummary = "summary.json";
constexpr const char* kStagingPrefix = ".staging-";
constexpr const char* kJournal = ".commit";  // in the staging folder, outputs.h
// A killed run's journal whose commit could not be finished: never retried
// (a later run's result may be in place by then), its folder kept.
constexpr const char* kFailedJournal = ".commit-failed";

// The staging folders this process made: one named with this PID that is
// not among them was left by an earlier process that had the same PID (a
// restarted container's dxct is often PID 1 again).
std::mutex own_staging_mutex;
std::set<std::string>& own_staging() {
  static std::set<std::string> names;
  return names;
}
// What a result folder holds (reconstruct, live's rounds and final,
// reconstruct-htc2022): an older run's file that the new one does not write
// goes when it is committed.
const char* const kResultFiles[] = {"labels.tif",       "confidence.tif",     "labels.png",
                                    "labels_axial.png", "labels_coronal.png", "labels_sagittal.png",
                                    "comparison.png",   kSummary};

[[noreturn]] void fail(const fs::path& folder, const std::string& reason) {
  throw std::runtime_error("cannot write the result folder '" + folder.string() + "': " + reason);
}

// A staging folder is named .staging-PID-XXXXXX: one whose process is gone
// was left by a killed run; one whose process lives belongs to another run
// writing the same folder.
bool left_by_a_dead_process(const std::string& name) {
  const size_t start = std::strlen(kStagingPrefix), end = name.find('-', start);
  if (end == std::string::npos) return true;
  const long pid = std::strtol(name.c_str() + start, nullptr, 10);
  if (pid == static_cast<long>(::getpid())) {
    std::lock_guard<std::mutex> lock(own_staging_mutex);
    return own_staging().count(name) == 0;
  }
  return pid <= 0 || (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH);
}

// The commit a killed run began (its journal and its new summary.json still
// staged) carried to its end, as commit() would have: the old summary out,
// every staged file in, an older result's other files removed, the new
// summary last. Returns false (and leaves the staging folder) on a failure.
bool finish_killed_commit(const fs::path& folder, const fs::path& staging) {
  std::ifstream in(staging / kJournal);
  std::string first;
  if (!std::getline(in, first) || (first != "had_result 0" && first != "had_result 1")) return false;
  std::vector<std::string> names;
  for (std::string name; std::getline(in, name);) {
    if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..") return false;
    names.push_back(name);
  }
  try {
    if (fs::exists(folder / kSummary)) {
      fs::remove(folder / kSummary);
      storage::sync_file(folder);
    }
    for (const std::string& name : names) {
      if (name != kSummary && fs::exists(staging / name)) fs::rename(staging / name, folder / name);
    }
    if (first == "had_result 1") {
      for (const char* name : kResultFiles) {
        if (std::find(names.begin(), names.end(), name) == names.end() && fs::is_regular_file(folder / name)) {
          fs::remove(folder / name);
        }
      }
    }
    storage::sync_file(folder);
    storage::rename_durably(staging / kSummary, folder / kSummary);
  } catch (const std::exception&) {
    return false;
  }
  return true;
}

}  // namespace

size_t remove_stale_staging(const fs::path& folder) {
  size_t removed = 0;
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    std::error_code ignored;
    if (name.rfind(kStagingPrefix, 0) == 0 && it->is_directory(ignored) && left_by_a_dead_process(name)) {
      if (fs::exists(it->path() / kFailedJournal, ignored)) continue;  // kept, as below
      // Killed while committing: the new result is whole in the staging
      // folder and the folder; finish putting it in place.
      if (fs::exists(it->path() / kJournal, ignored) && fs::exists(it->path() / kSummary, ignored) &&
          !finish_killed_commit(folder, it->path())) {
        // Kept (nothing of it is lost) and not tried again.
        fs::rename(it->path() / kJournal, it->path() / kFailedJournal, ignored);
        continue;
      }
      removed += fs::remove_all(it->path(), ignored) > 0 ? 1 : 0;
    }
  }
  return removed;
}

ResultFolder::ResultFolder(fs::path folder) : folder_(std::move(folder)) {
  std::error_code ec;
  fs::create_directories(folder_, ec);
  if (ec) fail(folder_, ec.message() + "; check the path and its permissions");
  remove_stale_staging(folder_);
  std::string pattern =
      (folder_ / (std::string(kStagingPrefix) + std::to_string(::getpid()) + "-XXXXXX")).string();
  if (::mkdtemp(pattern.data()) == nullptr) {
    fail(folder_, "cannot create a staging folder in it: " + std::generic_category().message(errno) +
                      "; check that it is writable");
  }
  staging_ = pattern;
  std::lock_guard<std::mutex> lock(own_staging_mutex);
  own_staging().insert(staging_.filename().string());
}

ResultFolder::~ResultFolder() {
  std::error_code ignored;
  if (!keep_staging_) fs::remove_all(staging_, ignored);
}

void ResultFolder::commit() {
  std::vector<std::string> names;
  std::error_code ec;
  for (fs::directory_iterator it(staging_, ec), end; !ec && it != end; it.increment(ec)) {
    names.push_back(it->path().filename().string());
  }
  if (ec) fail(folder_, "cannot list '" + staging_.string() + "': " + ec.message());
  if (std::find(names.begin(), names.end(), kSummary) == names.end()) {
    throw std::logic_error("ResultFolder::commit: no summary.json staged");
  }
  for (const std::string& name : names) {
    const fs::path target = folder_ / name;
    if (fs::exists(fs::symlink_status(target)) && !fs::is_regular_file(fs::symlink_status(target))) {
      fail(folder_, "'" + target.string() + "' is not a file; remove it or choose another output folder");
    }
  }
  // From here the old result is replaced. Its files (summary.json first)
  // are moved aside into the staging folder, the new ones moved in, and
  // summary.json comes last; a move that fails puts the old files back, so
  // a failed commit leaves the previous result. Killed midway, the folder
  // has no summary.json. An older run's files go only where there was an
  // older run (its summary.json): a folder of other files keeps them.
  // Folder syncs order it: the old summary gone before any other file
  // moves, every file in place before the new summary names them.
  const bool had_result = fs::exists(folder_ / kSummary, ec);
  std::vector<std::string> displaced{kSummary};
  for (const std::string& name : names) {
    if (name != kSummary) displaced.push_back(name);
  }
  if (had_result) {
    for (const char* name : kResultFiles) {
      if (std::find(displaced.begin(), displaced.end(), name) == displaced.end()) displaced.push_back(name);
    }
  }
  // The journal: a run killed from here on has its commit finished by the
  // next one (remove_stale_staging).
  std::ostringstream journal;
  journal << "had_result " << (had_result ? 1 : 0) << "\n";
  for (const std::string& name : names) journal << name << "\n";
  try {
    storage::write_text_atomic(staging_ / kJournal, journal.str());
  } catch (const std::exception& e) {
    fail(folder_, e.what());
  }
  const fs::path aside = staging_ / ".previous";
  fs::create_directory(aside, ec);
  if (ec) fail(folder_, "cannot create '" + aside.string() + "': " + ec.message());
  std::vector<std::string> set_aside, moved_in;
  // The new files out (the new summary first, if it got in), the old ones
  // back, and the old summary last, once its files are in place.
  auto roll_back = [&](const std::string& reason) {
    std::error_code ignored;
    fs::remove(staging_ / kJournal, ignored);  // this commit is not to be finished
    bool restored = true;
    auto move = [&](const fs::path& from, const fs::path& to) {
      fs::rename(from, to, ignored);
      restored = restored && !ignored;
    };
    auto sync = [&] {
      try {
        storage::sync_file(folder_);
      } catch (const std::exception&) {
        restored = false;
      }
    };
    if (!fs::exists(staging_ / kSummary) && fs::exists(folder_ / kSummary)) move(folder_ / kSummary, staging_ / kSummary);
    for (auto it = moved_in.rbegin(); it != moved_in.rend(); ++it) move(folder_ / *it, staging_ / *it);
    for (const std::string& name : set_aside) {
      if (name != kSummary) move(aside / name, folder_ / name);
    }
    sync();
    if (std::find(set_aside.begin(), set_aside.end(), kSummary) != set_aside.end()) {
      move(aside / kSummary, folder_ / kSummary);
      sync();
    }
    if (restored) fail(folder_, reason + "; the previous result is as it was");
    // What could not be put back is kept where the staging folder's removal does not reach.
    const fs::path kept = folder_ / ("previous-result-" + std::to_string(::getpid()));
    fs::rename(aside, kept, ignored);
    if (ignored) keep_staging_ = true;
    fail(folder_, reason + "; the previous result could not be put back in full (its files are in '" +
                      (ignored ? aside : kept).string() + "')");
  };
  // The old summary first, synced: no summary.json names a set of files
  // that is changing.
  for (const std::string& name : displaced) {
    // Files only: a folder named like a result file is the user's (a staged
    // name's target was checked to be a file above).
    const auto status = fs::symlink_status(folder_ / name);
    if (!fs::is_regular_file(status) && !fs::is_symlink(status)) continue;
    fs::rename(folder_ / name, aside / name, ec);
    if (ec) roll_back("cannot move the old '" + name + "' aside: " + ec.message());
    set_aside.push_back(name);
    if (name == kSummary) {
      try {
        storage::sync_file(folder_);
      } catch (const std::exception& e) {
        roll_back(e.what());
      }
    }
  }
  for (const std::string& name : names) {
    if (name == kSummary) continue;
    fs::rename(staging_ / name, folder_ / name, ec);
    if (ec) roll_back("cannot move '" + name + "' into it: " + ec.message());
    moved_in.push_back(name);
  }
  try {
    storage::sync_file(folder_);
    storage::rename_durably(staging_ / kSummary, folder_ / kSummary);
  } catch (const std::exception& e) {
    roll_back(e.what());
  }
  fs::remove_all(staging_, ec);
}

void check_output_folder(const fs::path& out, const std::string& option) {
  if (out.empty()) throw std::invalid_argument(option + " is empty; give the folder to write");
  std::error_code ec;
  const auto status = fs::status(out, ec);
  if (fs::exists(status) && !fs::is_directory(status)) {
    throw std::invalid_argument(option + " '" + out.string() +
                                "' is a file, not a folder; give a folder (it is created if missing)");
  }
  fs::path existing = fs::absolute(out, ec);
  while (!fs::exists(existing, ec) && existing.has_parent_path() && existing != existing.parent_path()) {
    existing = existing.parent_path();
  }
  if (!fs::is_directory(existing, ec)) {
    throw std::invalid_argument(option + " '" + out.string() + "': '" + existing.string() +
                                "' is not a folder; give a path inside a folder");
  }
  if (::access(existing.c_str(), W_OK | X_OK) != 0) {
    throw std::invalid_argument(option + " '" + out.string() + "': cannot write in '" + existing.string() +
                                "' (" + std::generic_category().message(errno) +
                                "); choose a folder you may write to");
  }
}

void check_output_file(const fs::path& out, const std::string& option) {
  if (out.empty()) throw std::invalid_argument(option + " is empty; give the file to write");
  std::error_code ec;
  if (fs::is_directory(out, ec)) {
    throw std::invalid_argument(option + " '" + out.string() + "' is a folder; give a file name in it, e.g. '" +
                                (out / "out.json").string() + "'");
  }
  check_output_folder(out.has_parent_path() ? out.parent_path() : fs::path("."), option + " '" + out.string() +
                                                                                     "': its folder");
}

void write_output_file(const fs::path& out, const std::string& text) {
  if (out.has_parent_path()) fs::create_directories(out.parent_path());
  storage::write_text_atomic(out, text);
}

std::vector<std::string> write_label_previews(const std::filesystem::path& folder,
                                              const std::vector<uint8_t>& labels,
                                              const recon::VolumeGeometry& v, int material_count) {
  auto at = [&](int64_t k, int64_t i, int64_t j) { return labels[(k * v.ny + i) * v.nx + j]; };
  if (v.nz == 1) {
    cv::Mat m(static_cast<int>(v.ny), static_cast<int>(v.nx), CV_8U);
    for (int64_t i = 0; i < v.ny; ++i)
      for (int64_t j = 0; j < v.nx; ++j) m.at<uint8_t>(i, j) = at(0, i, j);
    write_png(folder / "labels.png", colourize_labels(m, material_count));
    return {"labels.png"};
  }
  cv::Mat axial(v.ny, v.nx, CV_8U), coronal(v.nz, v.nx, CV_8U), sagittal(v.nz, v.ny, CV_8U);
  for (int64_t i = 0; i < v.ny; ++i)
    for (int64_t j = 0; j < v.nx; ++j) axial.at<uint8_t>(i, j) = at(v.nz / 2, i, j);
  // Coronal and sagittal slices show z upwards.
  for (int64_t k = 0; k < v.nz; ++k) {
    for (int64_t j = 0; j < v.nx; ++j) coronal.at<uint8_t>(v.nz - 1 - k, j) = at(k, v.ny / 2, j);
    for (int64_t i = 0; i < v.ny; ++i) sagittal.at<uint8_t>(v.nz - 1 - k, i) = at(k, i, v.nx / 2);
  }
  write_png(folder / "labels_axial.png", colourize_labels(axial, material_count));
  write_png(folder / "labels_coronal.png", colourize_labels(coronal, material_count));
  write_png(folder / "labels_sagittal.png", colourize_labels(sagittal, material_count));
  return {"labels_axial.png", "labels_coronal.png", "labels_sagittal.png"};
}

}  // namespace dxct::apps
