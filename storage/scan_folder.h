// The scan folder: the interop contract of dxct (docs/scan_format.md).
//
//   SCAN/scan.json         geometry, volume, materials, data, optional truth
//   SCAN/<projections>     float32 or uint16 TIFF (2D: one page
//                          [n_proj x cols]; 3D: one page per projection
//                          [rows x cols]) or a folder of single-page TIFFs
//   SCAN/<flat>, <dark>    intensity data only: TIFF pages [rows x cols]
//                          (2D: [k x cols]), averaged over pages and, in 2D,
//                          over the k rows
//   SCAN/<truth>           optional uint8 label TIFF ([ny x nx]; 3D: nz pages)
//
// read_scan_folder validates everything before returning and throws
// ScanError with a message that names the problem and the fix.
#pragma once

#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "preprocessing/flat_field.h"
#include "recon/geometry/geometry.h"
#include "recon/geometry/materials.h"

namespace dxct::storage {

class ScanError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// What scan.json describes, without the pixel data.
struct ScanHeader {
  recon::ProjectionGeometry geometry;
  // The circular parameters geometry.vectors were expanded from (angles
  // included), when scan.json gave angles_rad; unset for vectors. Not
  // written by to_json, which writes vectors.
  std::optional<recon::CircularGeometry> circular;
  recon::VolumeGeometry volume;
  std::vector<recon::Material> materials;
  std::string data_kind;    // "log" or "intensity"
  std::string projections;  // path relative to the scan folder
  std::string flat, dark;   // intensity only
  std::string truth;        // empty when absent
  // data.saturation_counts (intensity only): raw counts at or above it are
  // invalid; infinity (the default) when absent.
  double saturation_counts = std::numeric_limits<double>::infinity();
  // data.projection_indices (optional): each projection's frame index, one
  // per geometry vector, increasing; the scan store records them so that a
  // restart knows which frame file each listed geometry belongs to.
  std::vector<int64_t> projection_indices;
};

// A scan ready for reconstruction: optical depths and per-pixel weights.
struct Scan {
  ScanHeader header;
  std::vector<float> tau;      // [n_proj][rows][cols]
  std::vector<float> weights;  // same layout; 0 marks an invalid pixel
  preprocessing::InvalidPixelCounts invalid;
  std::vector<uint8_t> truth;  // [nz][ny][nx] labels; empty when absent
};

// Parse and validate scan.json content (geometry, volume, materials, data).
// Circular geometries are expanded to vectors (recon::expand).
ScanHeader parse_scan_header(const nlohmann::json& scan_json);
// The scan.json content for a header: geometry always written as vectors
// (2D: 6 numbers per row, 3D: 12), so any geometry round-trips exactly.
nlohmann::json to_json(const ScanHeader& header);

// Reads SCAN/scan.json and its data; applies dark/flat and -log for
// intensity data. Throws ScanError.
Scan read_scan_folder(const std::filesystem::path& folder);

// Writing a scan folder (simulate, live recording). Every file is written
// atomically (temporary file, then rename); scan.json is written last.
struct LogProjections {
  std::vector<float> tau;  // [n_proj][rows][cols]
};
struct IntensityProjections {
  std::vector<uint16_t> counts;  // [n_proj][rows][cols]
  std::vector<uint16_t> flat;    // [rows][cols]
  std::vector<uint16_t> dark;    // [rows][cols]
};
// header.projections / flat / dark / truth name the files to write (defaults
// "projections.tif", "flat.tif", "dark.tif", "truth.tif" when empty).
void write_scan_folder(const std::filesystem::path& folder, ScanHeader header,
                       const LogProjections& data,
                       const std::vector<uint8_t>& truth = {});
void write_scan_folder(const std::filesystem::path& folder, ScanHeader header,
                       const IntensityProjections& data,
                       const std::vector<uint8_t>& truth = {});

}  // namespace dxct::storage
