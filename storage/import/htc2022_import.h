// The Helsinki Tomography Challenge 2022 data (MATLAB v5/v7.3 .mat files,
// read with libmatio) as dxct scan folders (docs/htc2022.md).
//
//   htc2022_<id>_full.mat             struct CtDataFull
//   htc2022_<id>_limited.mat          struct CtDataLimited
//     .sinogram   [n_angles x n_det] double, already flat-field corrected
//                 and -log transformed (optical depth; may be slightly < 0)
//     .parameters.angles                  [1 x n_angles] degrees
//     .parameters.distanceSourceOrigin    mm
//     .parameters.distanceSourceDetector  mm
//     .parameters.geometricMagnification  DSD / DSO
//     .parameters.effectivePixelSizePost  mm, detector pitch at the origin
//     .parameters.numDetectorsPost        n_det
//   htc2022_<id>[_full]_recon_fbp_seg.mat  reconFullFbpSeg [512 x 512] {0, 1}
//
// Geometry: the organisers' ASTRA `fanflat` geometry (HelTomo), which uses
// the effective pixel as unit: detector spacing M, source-origin DSO / eff,
// origin-detector (DSD - DSO) / eff. In mm that is a flat detector of pitch
// M * eff, SO = DSO, OD = DSD - DSO, and a 512 x 512 grid of eff-sized
// pixels centred on the rotation axis. ASTRA's fanflat and 2D volume
// conventions are those of docs/scan_format.md (geom_2vec; row 0 at the top),
// and MATLAB arrays are column-major, so element (r, c) of a MATLAB matrix
// is data[r + c * rows]: sinogram row = angle, column = detector bin; image
// row = our voxel row, column = our voxel column. The real-data check that
// these conventions are right is in docs/htc2022.md.
//
// Every reader throws ImportError naming the file and the field that is
// missing or malformed. Tests: tests/storage/test_htc2022_import.cpp.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "recon/geometry/materials.h"
#include "storage/scan_folder.h"

namespace dxct::storage {

class ImportError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Htc2022Sinogram {
  std::string struct_name;  // "CtDataFull" or "CtDataLimited"
  int64_t angles = 0, detectors = 0;
  std::vector<double> sinogram;  // [angles][detectors], row-major
  std::vector<double> angles_deg;
  double source_origin_mm = 0.0;
  double source_detector_mm = 0.0;
  double magnification = 0.0;
  double effective_pixel_mm = 0.0;

  double origin_detector_mm() const { return source_detector_mm - source_origin_mm; }
  double detector_pitch_mm() const { return magnification * effective_pixel_mm; }
};

// Reads CtDataFull or CtDataLimited (whichever the file holds).
Htc2022Sinogram read_htc2022_sinogram(const std::filesystem::path& mat_file);

// A 2D label image from a .mat file: the variable `name` (default: the only
// numeric 2D variable in the file, e.g. reconFullFbpSeg), row-major
// [ny][nx]; every value must be a non-negative integer < 256.
struct LabelImage {
  int64_t ny = 0, nx = 0;
  std::vector<uint8_t> labels;
};
LabelImage read_mat_labels(const std::filesystem::path& mat_file, const std::string& name = "");

// The official segmentation next to a sinogram file, by the challenge's
// names: htc2022_ta_full.mat -> htc2022_ta_full_recon_fbp_seg.mat,
// htc2022_01a_limited.mat -> htc2022_01a_recon_fbp_seg.mat.
std::optional<std::filesystem::path> find_htc2022_segmentation(const std::filesystem::path& mat_file);

// A materials file (configs/materials/htc2022.json):
//   {"materials": [{"name", "mu_per_mm"}, ...], "calibration": {...},
//    "beam_hardening": {"coefficients": [c1, c2, ...], "tau_max": T}}
//   (optional; tau_max, where dxct calibrate records it: the largest depth
//   fitted, beyond which the polynomial goes on as its tangent)
// Only "materials" and "beam_hardening" are read; "calibration" documents
// how the values were obtained.
struct MaterialFile {
  std::vector<recon::Material> materials;
  std::vector<double> beam_hardening;  // tau_lin = sum_k c_k tau^k, k >= 1; empty: none
  double beam_hardening_tau_max = 0;   // 0: not recorded (the polynomial everywhere)
};
MaterialFile read_material_file(const std::filesystem::path& path);
// The calibrated HTC2022 materials built in (equal to
// configs/materials/htc2022.json; a test checks).
MaterialFile htc2022_builtin_materials();

// The scan header of an HTC2022 sinogram: fan2d, angles from the file,
// volume volume_size^2 of effective pixels (the official 512 x 512 grid by
// default), log data.
ScanHeader htc2022_scan_header(const Htc2022Sinogram& data,
                               const std::vector<recon::Material>& materials,
                               int64_t volume_size = 512);

struct Htc2022ImportOptions {
  std::filesystem::path input;                // *_full.mat or *_limited.mat
  std::filesystem::path out;                  // scan folder to write
  std::optional<std::filesystem::path> truth;  // default: found by name
  bool find_truth = true;                      // look for it next to input
  std::optional<std::filesystem::path> materials;  // default: built in
  bool beam_hardening = false;  // apply the material file's linearization
  int64_t volume_size = 512;
};
struct Htc2022ImportResult {
  ScanHeader header;
  std::optional<std::filesystem::path> truth;  // the segmentation used
  int64_t negative_values = 0;  // optical depths < 0 in the file (kept)
};
// Reads and checks everything, then writes the scan folder (scan.json with
// the geometry as vectors, projections.tif float32, truth.tif uint8) and
// import.json (source files, struct, parameters, corrections).
Htc2022ImportResult import_htc2022(const Htc2022ImportOptions& options);

}  // namespace dxct::storage
