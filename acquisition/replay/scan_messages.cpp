#include "acquisition/replay/scan_messages.h"

#include <cmath>
#include <cstring>

#include <nlohmann/json.hpp>

#include "storage/scan_folder.h"
#include "storage/tiff_io.h"

namespace dxct::acquisition {

namespace {

namespace fs = std::filesystem;
using protocol::FrameKind;
using protocol::FrameMessage;
using protocol::PixelType;

// Rows [first, first + rows) of a page as one frame.
FrameMessage frame_of(const cv::Mat& page, int first, int rows, FrameKind kind, uint32_t index) {
  FrameMessage f;
  f.kind = kind;
  f.index = index;
  f.rows = static_cast<uint32_t>(rows);
  f.cols = static_cast<uint32_t>(page.cols);
  if (page.type() == CV_16U) {
    f.dtype = PixelType::uint16;
  } else if (page.type() == CV_32F) {
    f.dtype = PixelType::float32;
  } else {
    throw storage::ScanError("replay sends uint16 or float32 frames; found another pixel type");
  }
  const size_t row_bytes = static_cast<size_t>(page.cols) * page.elemSize();
  f.pixels.resize(row_bytes * static_cast<size_t>(rows));
  for (int r = 0; r < rows; ++r) std::memcpy(f.pixels.data() + r * row_bytes, page.ptr(first + r), row_bytes);
  return f;
}

// One frame per detector-sized block: 2D pages [k x cols] hold k frames.
// The pages come checked against the detector (storage's
// read_projection_pages / read_reference_pages), so the blocks divide them
// exactly and no row is left out.
std::vector<FrameMessage> frames_of(const std::vector<cv::Mat>& pages, int64_t rows, FrameKind kind) {
  std::vector<FrameMessage> out;
  uint32_t index = 0;
  for (const auto& page : pages) {
    for (int first = 0; first + rows <= page.rows; first += static_cast<int>(rows)) {
      out.push_back(frame_of(page, first, static_cast<int>(rows), kind, index++));
    }
  }
  return out;
}

// The header's geometry: what a scanner knows before the first frame. For a
// circular scan (scan.json gave angles_rad) that includes the pixel pitch
// and the source distances, and each frame then brings its angle, as a
// rotation stage's would: the server lists angles instead of vectors, and
// preprocessing.bin "auto" resolves from the header.
nlohmann::json header_geometry(const storage::ScanHeader& h) {
  const bool two_d = recon::is_2d(h.geometry.type);
  nlohmann::json detector{{"cols", h.geometry.cols}};
  if (!two_d) detector["rows"] = h.geometry.rows;
  nlohmann::json g{{"type", recon::to_string(h.geometry.type)}};
  if (h.circular) {
    const recon::CircularGeometry& c = *h.circular;
    detector["spacing_mm"] = two_d ? nlohmann::json(c.spacing_u_mm) : nlohmann::json{c.spacing_v_mm, c.spacing_u_mm};
    if (!recon::is_parallel(h.geometry.type)) {
      g["source_origin_mm"] = c.source_origin_mm;
      g["origin_detector_mm"] = c.origin_detector_mm;
    }
  }
  g["detector"] = std::move(detector);
  return g;
}

}  // namespace

std::vector<protocol::Message> scan_folder_messages(const fs::path& scan) {
  const nlohmann::json j = storage::read_scan_json(scan);
  const storage::ScanHeader h = storage::parse_scan_header_of(scan, j);

  nlohmann::json header{{"geometry", header_geometry(h)},
                        {"volume", j.at("volume")},
                        {"materials", j.at("materials")},
                        {"data", {{"kind", h.data_kind}}}};
  // What preprocessing needs besides the frames (the file names stay here).
  if (std::isfinite(h.saturation_counts)) header["data"]["saturation_counts"] = h.saturation_counts;
  std::vector<protocol::Message> out;
  out.push_back(protocol::ScanHeaderMessage{header.dump()});

  // Every page is read and checked before the first message goes out, so a
  // scan that `dxct reconstruct` would refuse is refused here, before
  // connecting, and not recorded by the server cropped or without flats.
  const recon::ProjectionGeometry& g = h.geometry;
  std::vector<FrameMessage> darks, flats;
  if (h.data_kind == "intensity") {
    darks = frames_of(storage::read_reference_pages(scan / h.dark, "data.dark", g), g.rows, FrameKind::dark);
    flats = frames_of(storage::read_reference_pages(scan / h.flat, "data.flat", g), g.rows, FrameKind::flat);
  }
  for (auto& f : darks) out.push_back(std::move(f));
  for (auto& f : flats) out.push_back(std::move(f));
  std::vector<FrameMessage> projections =
      frames_of(storage::read_projection_pages(scan / h.projections, g), g.rows, FrameKind::projection);
  if (static_cast<int64_t>(projections.size()) != h.geometry.projection_count()) {
    throw storage::ScanError("'" + scan.string() + "' holds " + std::to_string(projections.size()) +
                             " projections but its geometry lists " +
                             std::to_string(h.geometry.projection_count()));
  }
  for (size_t p = 0; p < projections.size(); ++p) {
    if (h.circular) {
      projections[p].angle_rad = h.circular->angles_rad[p];
    } else {
      projections[p].geometry_vector = h.geometry.vectors[p];
    }
    out.push_back(std::move(projections[p]));
  }
  out.push_back(protocol::EndOfScanMessage{static_cast<uint32_t>(h.geometry.projection_count()),
                                           static_cast<uint32_t>(darks.size()),
                                           static_cast<uint32_t>(flats.size())});
  return out;
}

}  // namespace dxct::acquisition
