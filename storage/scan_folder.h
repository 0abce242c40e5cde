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

// Declared, not included: OpenCV's headers are needed only by the callers
// of read_projection_pages / read_reference_pages.
namespace cv {
class Mat;
}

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

// The content of SCAN/scan.json, unchecked. Throws ScanError naming the
// file when the folder or the file is missing or unreadable, or the file is
// not JSON the parser can hold (a syntax error, a number like 1e999).
nlohmann::json read_scan_json(const std::filesystem::path& folder);
// parse_scan_header of SCAN/scan.json's content (read_scan_json), its
// errors prefixed with the file's path.
ScanHeader parse_scan_header_of(const std::filesystem::path& folder, const nlohmann::json& content);

// Reads SCAN/scan.json and its data; applies dark/flat and -log for
// intensity data, and weights the valid rays as ray_weights says
// (preprocessing/flat_field.h). Throws ScanError.
Scan read_scan_folder(const std::filesystem::path& folder,
                      preprocessing::RayWeights ray_weights = preprocessing::RayWeights::uniform);

// The pages of data.projections (a TIFF or a folder of TIFFs, path already
// joined to the scan folder), as stored, after the checks read_scan_folder
// makes: float32 or uint16; in 3D one page [rows x cols] per projection, in
// 2D one page [n_proj x cols] or one [1 x cols] page per projection. For
// readers that send the data on (replay), so they refuse what a
// reconstruction would refuse, with the same message. Throws ScanError.
std::vector<cv::Mat> read_projection_pages(const std::filesystem::path& path,
                                           const recon::ProjectionGeometry& g);
// The pages of a flat or dark file (field "data.flat" or "data.dark" for
// the message), as stored, after read_scan_folder's checks: float32 or
// uint16, each page [rows x cols] (2D: [k x cols], any k >= 1).
std::vector<cv::Mat> read_reference_pages(const std::filesystem::path& path,
                                          const std::string& field,
                                          const recon::ProjectionGeometry& g);

// Writing a scan folder (simulate, live recording). Every data file is
// written to a synced temporary file first; only when all are written is
// the old scan.json removed and are they renamed into place, scan.json
// last. A failure while writing leaves an old scan as it was; one during
// the renames leaves no scan.json (docs/scan_format.md).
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
