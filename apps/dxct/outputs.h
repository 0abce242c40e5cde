// Reconstruction outputs: labels.tif (uint8, one page per slice), colour PNG
// previews (three orthogonal central slices in 3D) and JSON, all atomic, and
// the result folder that holds them, replaced as a whole.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "recon/geometry/geometry.h"

namespace dxct::apps {

// A label image ([rows x cols] CV_8U) in the preview palette (label 0
// black), enlarged by an integer factor to about 256 pixels.
cv::Mat colourize_labels(const cv::Mat& labels, int material_count);

void write_labels_tiff(const std::filesystem::path& path, const std::vector<uint8_t>& labels,
                       const recon::VolumeGeometry& volume);

// 2D: labels.png; 3D: labels_axial.png (z), labels_coronal.png (y),
// labels_sagittal.png (x), each through the centre. Returns the file names.
std::vector<std::string> write_label_previews(const std::filesystem::path& folder,
                                              const std::vector<uint8_t>& labels,
                                              const recon::VolumeGeometry& volume,
                                              int material_count);

// A result folder's files (labels.tif, confidence.tif, the previews,
// summary.json) replaced as one. They are written into a staging folder
// inside it (staging()) and moved over the old ones by commit(): first
// the old summary.json and files are moved aside, then the new files are
// moved in, and summary.json comes last. So a run that fails while writing
// or committing, or is killed while writing, leaves the old result as it
// was (a failed move puts the old files back), one killed during the moves
// leaves a folder without summary.json whose commit the next
// remove_stale_staging finishes (the staging folder's `.commit` journal:
// "had_result 0|1", then the staged names, one per line), and a folder with
// a summary.json holds the files of one run: where the folder held an older result (its summary.json), that run's
// files that this one does not write (labels.png after a 3D run's
// labels_axial.png) are removed; other files in the folder are left alone.
class ResultFolder {
 public:
  // Creates the folder (and its parents) and the staging folder, removing
  // the staging folders of killed runs (not those of a run still writing);
  // throws std::runtime_error naming the folder.
  explicit ResultFolder(std::filesystem::path folder);
  ~ResultFolder();  // removes the staging folder and what it still holds
  ResultFolder(const ResultFolder&) = delete;
  ResultFolder& operator=(const ResultFolder&) = delete;

  const std::filesystem::path& folder() const { return folder_; }
  // Where the new files are written, under their final names.
  const std::filesystem::path& staging() const { return staging_; }
  // Moves the staged files into the folder (summary.json must be one); throws
  // std::runtime_error, before anything is moved, where a target is a folder,
  // and after putting the old files back where a move fails.
  void commit();

 private:
  std::filesystem::path folder_, staging_;
  bool keep_staging_ = false;  // a failed commit left the old result's files in it
};

// Removes the staging folders that killed runs left in folder (a result
// folder), not those of a process still running; returns how many. A run
// killed while committing (its journal and new summary.json staged) has its
// commit finished first (a staging folder whose commit cannot be finished
// is kept). The
// ResultFolder constructor calls it; dxct live calls it for the rounds
// folders of a recording it resumes, which no later round writes again.
size_t remove_stale_staging(const std::filesystem::path& folder);

// Checks an output folder option before a long run, without creating it:
// not empty, not an existing file, and its nearest existing parent a folder
// this process may write to. Throws std::invalid_argument naming `option`.
void check_output_folder(const std::filesystem::path& out, const std::string& option = "--out");
// The same for an output file: not empty, not a folder, and its folder
// (created when written) allowed as by check_output_folder.
void check_output_file(const std::filesystem::path& out, const std::string& option = "--out");
// Writes an output file atomically, creating its folder first.
void write_output_file(const std::filesystem::path& out, const std::string& text);

}  // namespace dxct::apps
