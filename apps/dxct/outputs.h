// Reconstruction outputs: labels.tif (uint8, one page per slice), colour PNG
// previews (three orthogonal central slices in 3D) and JSON, all atomic.
#pragma once

#include <cstdint>
#include <filesystem>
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

}  // namespace dxct::apps
