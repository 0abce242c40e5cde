// NeXus/HDF5 files written by CIL's NEXUSDataWriter (read with Debian's
// libhdf5, C API) as dxct scan folders: the FIPS gel phantom
// (docs/gel_phantom.md).
//
// Acquisition data (data_type "AcquisitionData", dimension "2D"):
//   entry1/tomo_entry/data/data              [channel][angle][horizontal]
//       (or [angle][horizontal]) numbers, already -log (optical depth);
//       attributes geometry ("cone" | "parallel"), dimension, dim0.., num_pixels_h,
//       pixel_size_h (mm), panel_origin ("bottom-left" default, as CIL),
//       num_channels
//   entry1/tomo_entry/config/angles          [angle]; attributes angle_unit
//       ("radian" | "degree", CIL's default degree), initial_angle
//   entry1/tomo_entry/config/source/position      (x, y)  cone only
//   entry1/tomo_entry/config/ray/direction        (x, y)  parallel only
//   entry1/tomo_entry/config/detector/position    (x, y)
//   entry1/tomo_entry/config/detector/direction_x (x, y)  (or direction_row)
//   entry1/tomo_entry/config/rotation_axis/position (x, y)
// Image data (data_type "ImageData", a 2D reconstruction such as
// FBP_pre_scan.nxs): data [horizontal_y][horizontal_x] with attributes
// voxel_num_x, voxel_num_y, voxel_size_x, voxel_size_y, center_x, center_y.
//
// Geometry: CIL's own conversion to ASTRA's 2D vector geometry
// (cil/plugins/astra/utilities/convert_geometry_to_astra_vec_2D.py):
// positions relative to the rotation axis, y negated (ASTRA's 2D frame is
// CIL's mirrored in y), every vector turned by +(initial_angle + angle),
// u = pixel_size_h * direction_x, negated when the panel origin is on the
// right. ASTRA's 2D vectors and image rows (row 0 at the top) are dxct's
// (docs/scan_format.md), and a CIL ImageData array holds ASTRA's image as
// it is, so dxct's volume rows are the reference's rows. The check on the
// real data is in docs/gel_phantom.md.
//
// Every reader throws ImportError naming the file and the dataset or
// attribute that is missing or malformed. Tests:
// tests/storage/test_nexus_import.cpp.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "recon/geometry/geometry.h"
#include "storage/import/htc2022_import.h"
#include "storage/scan_folder.h"

namespace dxct::storage {

struct NexusAcquisition {
  std::string geometry;  // "cone" or "parallel"
  int64_t channels = 1, angles = 0, detectors = 0;
  int64_t frame = 0;        // the channel read
  std::vector<float> data;  // [angles][detectors] of that channel
  std::vector<double> angles_rad;  // initial_angle included
  std::array<double, 2> source_position_mm{};   // cone
  std::array<double, 2> ray_direction{};        // parallel
  std::array<double, 2> detector_position_mm{};
  std::array<double, 2> detector_direction_x{};
  std::array<double, 2> rotation_axis_position_mm{};
  double pixel_size_mm = 0.0;
  std::string panel_origin = "bottom-left";
};

// Reads channel `frame` of the acquisition data and the geometry.
NexusAcquisition read_nexus_acquisition(const std::filesystem::path& file, int64_t frame = 0);

struct NexusImage {
  int64_t ny = 0, nx = 0;
  double voxel_x_mm = 0.0, voxel_y_mm = 0.0;
  double center_x_mm = 0.0, center_y_mm = 0.0;
  std::vector<float> values;  // [ny][nx], rows as stored
};
NexusImage read_nexus_image(const std::filesystem::path& file);

// dxct vectors (fan2d or parallel2d) from CIL's geometry, as described above.
recon::ProjectionGeometry nexus_projection_geometry(const NexusAcquisition& data);

// The magnification at the rotation axis: |source - detector| /
// |source - axis| (cone), 1 (parallel).
double nexus_magnification(const NexusAcquisition& data);

// Labels of an image by nearest material: thresholds at the midpoints
// between the materials' mu in increasing order, each label the material's
// index in `materials` (which may list them in any order).
std::vector<uint8_t> segment_at_midpoints(const std::vector<float>& values,
                                          const std::vector<recon::Material>& materials);

// The FIPS gel phantom materials built in (equal to
// configs/materials/gel_phantom.json; a test checks).
MaterialFile gel_phantom_builtin_materials();

struct NexusImportOptions {
  std::filesystem::path input;
  std::filesystem::path out;
  int64_t frame = 0;
  std::optional<std::filesystem::path> materials;  // default: built in
  // A CIL ImageData reconstruction of the same object (FBP_pre_scan.nxs):
  // its grid becomes the volume (pixel-aligned outputs), the image is
  // written as reference.tif (float32) and its segmentation at the
  // materials' midpoints as truth.tif.
  std::optional<std::filesystem::path> reference;
  // Without a reference: volume_size^2 voxels of pixel_size / magnification.
  int64_t volume_size = 256;
  std::optional<double> voxel_mm;
};
struct NexusImportResult {
  ScanHeader header;
  int64_t negative_values = 0;  // optical depths < 0 (kept)
  int64_t channels = 1;
};
// Reads and checks everything, then writes the scan folder (scan.json with
// the geometry as vectors, projections.tif float32, optional truth.tif and
// reference.tif) and import.json (source, frame, geometry as read).
NexusImportResult import_nexus(const NexusImportOptions& options);

}  // namespace dxct::storage
