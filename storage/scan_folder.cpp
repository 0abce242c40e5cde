#include "storage/scan_folder.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <system_error>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::storage {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kScanJson = "scan.json";

// ---------------------------------------------------------------------------
// JSON access with errors that name the JSON path.

std::string show(const json& value) {
  std::string text = value.dump();
  if (text.size() > 60) text = text.substr(0, 57) + "...";
  return text;
}

std::string join(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}

std::string index_path(const std::string& parent, size_t index) {
  return parent + "[" + std::to_string(index) + "]";
}

void expect_object(const json& value, const std::string& path,
                   const std::string& what) {
  if (!value.is_object()) {
    throw ScanError(path + " must be a JSON object (" + what + "), found " +
                    show(value));
  }
}

void check_keys(const json& object, const std::string& path,
                std::initializer_list<const char*> allowed) {
  for (const auto& item : object.items()) {
    bool known = false;
    for (const char* key : allowed) known = known || item.key() == key;
    if (known) continue;
    std::string list;
    for (const char* key : allowed) {
      list += (list.empty() ? "" : ", ") + std::string(key);
    }
    throw ScanError("unknown key '" + join(path, item.key()) +
                    "'; the keys of " + (path.empty() ? "scan.json" : path) +
                    " are: " + list +
                    " (see docs/scan_format.md)");
  }
}

const json* find(const json& object, const char* key) {
  auto it = object.find(key);
  return it == object.end() ? nullptr : &*it;
}

const json& require(const json& object, const std::string& parent,
                    const char* key, const std::string& hint) {
  const json* value = find(object, key);
  if (value == nullptr) {
    throw ScanError("scan.json lacks " + join(parent, key) + "; " + hint);
  }
  return *value;
}

double number_value(const json& value, const std::string& path,
                    const std::string& hint) {
  if (!value.is_number() || !std::isfinite(value.get<double>())) {
    throw ScanError(path + " must be a finite number (" + hint + "), found " +
                    show(value));
  }
  return value.get<double>();
}

double positive_number(const json& value, const std::string& path,
                       const std::string& hint) {
  const double x = number_value(value, path, hint);
  if (!(x > 0)) {
    throw ScanError(path + " must be positive (" + hint + "), found " +
                    show(value));
  }
  return x;
}

int64_t positive_integer(const json& value, const std::string& path,
                         const std::string& hint) {
  if (!value.is_number_integer() || value.get<int64_t>() < 1) {
    throw ScanError(path + " must be a positive integer (" + hint +
                    "), found " + show(value));
  }
  return value.get<int64_t>();
}

std::string nonempty_string(const json& value, const std::string& path,
                            const std::string& hint) {
  if (!value.is_string() || value.get<std::string>().empty()) {
    throw ScanError(path + " must be a non-empty string (" + hint +
                    "), found " + show(value));
  }
  return value.get<std::string>();
}

const json& nonempty_array(const json& value, const std::string& path,
                           const std::string& hint) {
  if (!value.is_array() || value.empty()) {
    throw ScanError(path + " must be a non-empty list (" + hint +
                    "), found " + show(value));
  }
  return value;
}

// ---------------------------------------------------------------------------
// scan.json sections.

// circular_out gets the circular parameters (angles included) when the
// geometry gives angles_rad.
recon::ProjectionGeometry parse_geometry(const json& root, std::optional<recon::CircularGeometry>& circular_out) {
  const json& g = require(root, "", "geometry",
                          "add a geometry object with type, detector and "
                          "angles_rad or vectors");
  expect_object(g, "geometry", "type, detector, angles_rad or vectors");
  check_keys(g, "geometry", {"type", "detector", "angles_rad", "vectors",
                             "source_origin_mm", "origin_detector_mm"});

  const std::string type_name = nonempty_string(
      require(g, "geometry", "type",
              "use one of: parallel2d, fan2d, parallel3d, cone3d"),
      "geometry.type", "parallel2d, fan2d, parallel3d or cone3d");
  recon::GeometryType type;
  try {
    type = recon::parse_geometry_type(type_name);
  } catch (const std::invalid_argument& e) {
    throw ScanError(std::string("geometry.type: ") + e.what());
  }
  const bool two_d = recon::is_2d(type);
  const bool parallel = recon::is_parallel(type);

  const json& det = require(g, "geometry", "detector",
                            two_d ? "add geometry.detector with cols"
                                  : "add geometry.detector with rows and cols");
  expect_object(det, "geometry.detector", "cols, rows in 3D, spacing_mm");
  check_keys(det, "geometry.detector", {"cols", "rows", "spacing_mm"});
  const int64_t cols = positive_integer(
      require(det, "geometry.detector", "cols",
              "give the number of detector columns"),
      "geometry.detector.cols", "number of detector columns");
  int64_t rows = 1;
  if (two_d) {
    if (const json* r = find(det, "rows")) {
      if (!r->is_number_integer() || r->get<int64_t>() != 1) {
        throw ScanError("geometry.detector.rows is " + show(*r) + " but " +
                        type_name + " is a 2D geometry with one detector "
                        "row; drop geometry.detector.rows or use a 3D type "
                        "(parallel3d, cone3d)");
      }
    }
  } else {
    rows = positive_integer(
        require(det, "geometry.detector", "rows",
                "a 3D geometry needs the number of detector rows"),
        "geometry.detector.rows", "number of detector rows");
  }

  const json* angles = find(g, "angles_rad");
  const json* vectors = find(g, "vectors");
  if (angles != nullptr && vectors != nullptr) {
    throw ScanError("geometry has both angles_rad and vectors; give "
                    "angles_rad for a circular scan or vectors for one row "
                    "per projection, not both");
  }
  if (angles == nullptr && vectors == nullptr) {
    throw ScanError("geometry lacks both angles_rad and vectors; give "
                    "geometry.angles_rad (circular scan) or geometry.vectors "
                    "(one row per projection)");
  }

  recon::ProjectionGeometry geometry;
  if (angles != nullptr) {
    recon::CircularGeometry circular;
    circular.type = type;
    circular.rows = rows;
    circular.cols = cols;
    nonempty_array(*angles, "geometry.angles_rad",
                   "one angle in radians per projection");
    for (size_t a = 0; a < angles->size(); ++a) {
      circular.angles_rad.push_back(
          number_value((*angles)[a], index_path("geometry.angles_rad", a),
                       "an angle in radians"));
    }
    const json& spacing = require(
        det, "geometry.detector", "spacing_mm",
        two_d ? "give the detector pixel pitch in mm"
              : "give the detector pixel pitch in mm, a number or "
                "[row_spacing, col_spacing]");
    if (!two_d && spacing.is_array()) {
      if (spacing.size() != 2) {
        throw ScanError("geometry.detector.spacing_mm must be a number or "
                        "[row_spacing, col_spacing], found " + show(spacing));
      }
      circular.spacing_v_mm = positive_number(
          spacing[0], "geometry.detector.spacing_mm[0]", "row spacing in mm");
      circular.spacing_u_mm = positive_number(
          spacing[1], "geometry.detector.spacing_mm[1]",
          "column spacing in mm");
    } else {
      const double s = positive_number(
          spacing, "geometry.detector.spacing_mm",
          two_d ? "detector pixel pitch in mm"
                : "pixel pitch in mm, or [row_spacing, col_spacing]");
      circular.spacing_u_mm = circular.spacing_v_mm = s;
    }
    if (parallel) {
      for (const char* key : {"source_origin_mm", "origin_detector_mm"}) {
        if (find(g, key) != nullptr) {
          throw ScanError("geometry." + std::string(key) + " is only for "
                          "fan2d and cone3d; remove it from a " + type_name +
                          " geometry");
        }
      }
    } else {
      circular.source_origin_mm = positive_number(
          require(g, "geometry", "source_origin_mm",
                  "give the source-to-rotation-axis distance in mm"),
          "geometry.source_origin_mm", "source-to-axis distance in mm");
      circular.origin_detector_mm = number_value(
          require(g, "geometry", "origin_detector_mm",
                  "give the rotation-axis-to-detector distance in mm"),
          "geometry.origin_detector_mm", "axis-to-detector distance in mm");
    }
    try {
      geometry = recon::expand(circular);
    } catch (const std::invalid_argument& e) {
      throw ScanError(std::string("geometry: ") + e.what());
    }
    circular_out = std::move(circular);
  } else {
    for (const char* key : {"source_origin_mm", "origin_detector_mm"}) {
      if (find(g, key) != nullptr) {
        throw ScanError("geometry." + std::string(key) + " is not used with "
                        "geometry.vectors (the rows hold the source); "
                        "remove it");
      }
    }
    if (find(det, "spacing_mm") != nullptr) {
      throw ScanError("geometry.detector.spacing_mm is not used with "
                      "geometry.vectors (the u and v vectors carry the pixel "
                      "pitch); remove it");
    }
    const size_t width = two_d ? 6 : 12;
    const char* layout = nullptr;
    switch (type) {
      case recon::GeometryType::parallel2d:
        layout = "[ray_x, ray_y, det_x, det_y, u_x, u_y]"; break;
      case recon::GeometryType::fan2d:
        layout = "[src_x, src_y, det_x, det_y, u_x, u_y]"; break;
      case recon::GeometryType::parallel3d:
        layout = "[ray(3), det(3), u(3), v(3)]"; break;
      case recon::GeometryType::cone3d:
        layout = "[src(3), det(3), u(3), v(3)]"; break;
    }
    nonempty_array(*vectors, "geometry.vectors", "one row per projection");
    geometry.type = type;
    geometry.rows = rows;
    geometry.cols = cols;
    for (size_t p = 0; p < vectors->size(); ++p) {
      const json& row = (*vectors)[p];
      const std::string path = index_path("geometry.vectors", p);
      if (!row.is_array() || row.size() != width) {
        throw ScanError(path + " has " +
                        (row.is_array() ? std::to_string(row.size()) +
                                              " numbers"
                                        : "value " + show(row)) +
                        "; a " + type_name + " row needs " +
                        std::to_string(width) + " numbers: " + layout);
      }
      std::array<double, 12> values{};
      for (size_t k = 0; k < width; ++k) {
        values[k] = number_value(row[k], index_path(path, k),
                                 std::string("entry of ") + layout);
      }
      if (two_d) {
        geometry.vectors.push_back(recon::from_2d_vector(
            {values[0], values[1], values[2], values[3], values[4],
             values[5]}));
      } else {
        geometry.vectors.push_back(values);
      }
    }
  }
  try {
    geometry.validate();
  } catch (const std::invalid_argument& e) {
    throw ScanError(std::string("geometry: ") + e.what());
  }
  return geometry;
}

recon::VolumeGeometry parse_volume(const json& root, recon::GeometryType type) {
  const bool two_d = recon::is_2d(type);
  const std::string shape_hint = two_d ? "[ny, nx] for a 2D geometry"
                                       : "[nz, ny, nx] for a 3D geometry";
  const json& v = require(root, "", "volume",
                          "add volume with shape and voxel_mm");
  expect_object(v, "volume", "shape and voxel_mm");
  check_keys(v, "volume", {"shape", "voxel_mm"});
  const json& shape = require(v, "volume", "shape", "give " + shape_hint);
  const size_t dims = two_d ? 2 : 3;
  if (!shape.is_array() || shape.size() != dims) {
    throw ScanError("volume.shape is " + show(shape) + " but geometry.type " +
                    recon::to_string(type) + " needs " + shape_hint);
  }
  std::vector<int64_t> n;
  for (size_t k = 0; k < dims; ++k) {
    n.push_back(positive_integer(shape[k], index_path("volume.shape", k),
                                 "a voxel count"));
  }
  const json& voxel = require(v, "volume", "voxel_mm",
                              "give the voxel size in mm, a number or one "
                              "number per shape entry");
  std::vector<double> size(dims);
  if (voxel.is_array()) {
    if (voxel.size() != dims) {
      throw ScanError("volume.voxel_mm has " + std::to_string(voxel.size()) +
                      " entries but volume.shape has " + std::to_string(dims) +
                      "; give one number, or one per shape entry in shape "
                      "order");
    }
    for (size_t k = 0; k < dims; ++k) {
      size[k] = positive_number(voxel[k], index_path("volume.voxel_mm", k),
                                "voxel size in mm");
    }
  } else {
    std::fill(size.begin(), size.end(),
              positive_number(voxel, "volume.voxel_mm", "voxel size in mm"));
  }
  recon::VolumeGeometry volume;
  if (two_d) {
    volume.nz = 1;
    volume.ny = n[0];
    volume.nx = n[1];
    volume.vz_mm = 1.0;
    volume.vy_mm = size[0];
    volume.vx_mm = size[1];
  } else {
    volume.nz = n[0];
    volume.ny = n[1];
    volume.nx = n[2];
    volume.vz_mm = size[0];
    volume.vy_mm = size[1];
    volume.vx_mm = size[2];
  }
  try {
    volume.validate();
  } catch (const std::invalid_argument& e) {
    throw ScanError(std::string("volume: ") + e.what());
  }
  return volume;
}

std::vector<recon::Material> parse_materials(const json& root) {
  const json& list = require(root, "", "materials",
                             "list at least two materials as "
                             "{\"name\": ..., \"mu_per_mm\": ...}");
  if (!list.is_array()) {
    throw ScanError("materials must be a list of {name, mu_per_mm}, found " +
                    show(list));
  }
  std::vector<recon::Material> materials;
  for (size_t m = 0; m < list.size(); ++m) {
    const std::string path = index_path("materials", m);
    const json& item = list[m];
    expect_object(item, path, "name and mu_per_mm");
    check_keys(item, path, {"name", "mu_per_mm"});
    recon::Material material;
    material.name = nonempty_string(
        require(item, path, "name", "give the material a name"),
        path + ".name", "material name");
    material.mu_per_mm = number_value(
        require(item, path, "mu_per_mm",
                "give the linear attenuation coefficient in 1/mm"),
        path + ".mu_per_mm", "attenuation coefficient in 1/mm");
    materials.push_back(material);
  }
  try {
    recon::validate_materials(materials);
  } catch (const std::invalid_argument& e) {
    throw ScanError(std::string("materials: ") + e.what());
  }
  return materials;
}

void parse_data(const json& root, ScanHeader& header) {
  const json& d = require(root, "", "data",
                          "add data with kind and projections");
  expect_object(d, "data", "kind, projections, flat, dark");
  check_keys(d, "data",
             {"kind", "projections", "flat", "dark", "saturation_counts", "projection_indices"});
  if (const json* indices = find(d, "projection_indices")) {
    const char* hint = "; give one frame index per projection, increasing, or remove the key";
    if (!indices->is_array()) {
      throw ScanError("data.projection_indices must be an array of integers, found " + show(*indices) + hint);
    }
    for (size_t k = 0; k < indices->size(); ++k) {
      const json& v = (*indices)[k];
      if (!v.is_number_integer() || v.get<int64_t>() < 0 || v.get<int64_t>() > 999999 ||
          (k > 0 && v.get<int64_t>() <= header.projection_indices.back())) {
        throw ScanError(index_path("data.projection_indices", k) + " is " + show(v) +
                        ", not an integer in [0, 999999] above the one before" + hint);
      }
      header.projection_indices.push_back(v.get<int64_t>());
    }
  }
  header.data_kind = nonempty_string(
      require(d, "data", "kind", "use one of: log, intensity"), "data.kind",
      "log or intensity");
  if (header.data_kind != "log" && header.data_kind != "intensity") {
    throw ScanError("unknown data.kind '" + header.data_kind +
                    "'; use one of: log, intensity");
  }
  header.projections = nonempty_string(
      require(d, "data", "projections",
              "give the projection TIFF (or folder of TIFFs) relative to "
              "the scan folder"),
      "data.projections", "a TIFF path relative to the scan folder");
  if (header.data_kind == "intensity") {
    header.flat = nonempty_string(
        require(d, "data", "flat",
                "intensity data needs a flat-field (open beam) TIFF"),
        "data.flat", "a TIFF path relative to the scan folder");
    header.dark = nonempty_string(
        require(d, "data", "dark", "intensity data needs a dark-field TIFF"),
        "data.dark", "a TIFF path relative to the scan folder");
    if (const json* s = find(d, "saturation_counts")) {
      header.saturation_counts = positive_number(
          *s, "data.saturation_counts",
          "raw counts at or above it are invalid");
    }
  } else {
    for (const char* key : {"flat", "dark", "saturation_counts"}) {
      if (find(d, key) != nullptr) {
        throw ScanError("data." + std::string(key) + " is only for "
                        "data.kind intensity; remove it, or set data.kind "
                        "to intensity for raw counts");
      }
    }
  }
}

// ---------------------------------------------------------------------------
// Pixel data.

std::string shape_text(std::initializer_list<int64_t> dims) {
  std::string text = "[";
  for (int64_t d : dims) {
    text += (text.size() > 1 ? " x " : "") + std::to_string(d);
  }
  return text + "]";
}

std::string shape_text(const cv::Mat& page) {
  return shape_text({page.rows, page.cols});
}

std::vector<cv::Mat> read_pages(const fs::path& path, FileOrder order) {
  std::error_code ec;
  return fs::is_directory(path, ec) ? read_tiff_folder(path, order)
                                    : read_tiff_pages(path);
}

void expect_float_or_u16(const std::vector<cv::Mat>& pages,
                         const std::string& field, const fs::path& path) {
  for (size_t p = 0; p < pages.size(); ++p) {
    const int depth = pages[p].depth();
    if (depth != CV_32F && depth != CV_16U) {
      throw ScanError(field + " '" + path.string() + "' page " +
                      std::to_string(p) + " holds " +
                      pixel_type_name(pages[p]) +
                      " pixels; store float32 or uint16");
    }
  }
}

void append_as_float(const cv::Mat& page, std::vector<float>& out) {
  cv::Mat converted;
  page.convertTo(converted, CV_32F);
  if (!converted.isContinuous()) converted = converted.clone();
  const float* begin = converted.ptr<float>();
  out.insert(out.end(), begin, begin + converted.total());
}

}  // namespace

std::vector<cv::Mat> read_projection_pages(const fs::path& path,
                                           const recon::ProjectionGeometry& g) {
  std::vector<cv::Mat> pages = read_pages(path, FileOrder::significant);
  expect_float_or_u16(pages, "data.projections", path);
  const int64_t n = g.projection_count(), rows = g.rows, cols = g.cols;
  const std::string count_fix =
      "; give one entry of geometry.angles_rad or geometry.vectors per "
      "projection, or check that the data is complete";
  if (recon::is_2d(g.type) && pages.size() == 1) {
    const cv::Mat& page = pages.front();
    if (page.cols != cols) {
      throw ScanError("data.projections '" + path.string() + "' does not "
                      "match geometry.detector.cols: expected a page of "
                      "[n_proj x cols] = " + shape_text({n, cols}) +
                      ", found " + shape_text(page) +
                      "; fix geometry.detector.cols or the data");
    }
    if (page.rows != n) {
      throw ScanError("data.projections '" + path.string() + "' holds " +
                      std::to_string(page.rows) + " projections (page rows) "
                      "but the geometry has " + std::to_string(n) +
                      ": expected " + shape_text({n, cols}) + ", found " +
                      shape_text(page) + count_fix);
    }
  } else {
    for (size_t p = 0; p < pages.size(); ++p) {
      if (pages[p].rows != rows || pages[p].cols != cols) {
        throw ScanError("data.projections '" + path.string() + "' page " +
                        std::to_string(p) + " does not match "
                        "geometry.detector: expected [rows x cols] = " +
                        shape_text({rows, cols}) + ", found " +
                        shape_text(pages[p]) +
                        (recon::is_2d(g.type)
                             ? " (2D data is one page [n_proj x cols] or "
                               "one [1 x cols] page per projection)"
                             : "") +
                        "; fix geometry.detector or the data");
      }
    }
    if (static_cast<int64_t>(pages.size()) != n) {
      throw ScanError("data.projections '" + path.string() + "' holds " +
                      std::to_string(pages.size()) + " projections (pages) "
                      "but the geometry has " + std::to_string(n) +
                      ": expected " + shape_text({n, rows, cols}) +
                      ", found " +
                      shape_text({static_cast<int64_t>(pages.size()), rows,
                                  cols}) + count_fix);
    }
  }
  return pages;
}

std::vector<cv::Mat> read_reference_pages(const fs::path& path,
                                          const std::string& field,
                                          const recon::ProjectionGeometry& g) {
  std::vector<cv::Mat> pages = read_pages(path, FileOrder::irrelevant);
  expect_float_or_u16(pages, field, path);
  const bool two_d = recon::is_2d(g.type);
  for (size_t p = 0; p < pages.size(); ++p) {
    const cv::Mat& page = pages[p];
    const bool fits = two_d ? page.cols == g.cols
                            : page.rows == g.rows && page.cols == g.cols;
    if (!fits) {
      throw ScanError(
          field + " '" + path.string() + "' page " + std::to_string(p) +
          " does not match geometry.detector: expected " +
          (two_d ? "[k x cols] = [k x " + std::to_string(g.cols) + "]"
                 : "[rows x cols] = " + shape_text({g.rows, g.cols})) +
          ", found " + shape_text(page) + "; fix geometry.detector or the " +
          field + " file");
    }
  }
  return pages;
}

namespace {

// Projection values [n_proj][rows][cols] after checking the page layout.
std::vector<float> read_projections(const fs::path& path,
                                    const recon::ProjectionGeometry& g) {
  std::vector<float> values;
  values.reserve(static_cast<size_t>(g.ray_count()));
  for (const cv::Mat& page : read_projection_pages(path, g)) append_as_float(page, values);
  return values;
}

// A flat or dark frame averaged over its pages (and, in 2D, its rows):
// rows * cols values; a pixel saturated in any of them stays saturated
// (preprocessing::reference_mean_pixel).
std::vector<float> read_reference(const fs::path& path,
                                  const std::string& field,
                                  const recon::ProjectionGeometry& g,
                                  double saturation_counts) {
  const std::vector<cv::Mat> pages = read_reference_pages(path, field, g);
  const bool two_d = recon::is_2d(g.type);
  const size_t frame = static_cast<size_t>(g.rows * g.cols);
  std::vector<double> sum(frame, 0.0), largest(frame, -std::numeric_limits<double>::infinity());
  int64_t frames = 0;
  for (const cv::Mat& page : pages) {
    cv::Mat values;
    page.convertTo(values, CV_64F);
    for (int r = 0; r < values.rows; ++r) {
      const double* row = values.ptr<double>(r);
      const size_t first = two_d ? 0 : static_cast<size_t>(r * g.cols);
      for (int c = 0; c < values.cols; ++c) {
        sum[first + c] += row[c];
        largest[first + c] = std::max(largest[first + c], row[c]);
      }
      if (two_d) ++frames;
    }
    if (!two_d) ++frames;
  }
  std::vector<float> mean(frame);
  for (size_t k = 0; k < frame; ++k) {
    mean[k] = preprocessing::reference_mean_pixel(sum[k], largest[k], static_cast<double>(frames),
                                                  saturation_counts);
  }
  return mean;
}

std::vector<uint8_t> read_truth(const fs::path& path, const ScanHeader& h) {
  std::vector<cv::Mat> pages = read_tiff_pages(path);
  const recon::VolumeGeometry& v = h.volume;
  const std::string expected =
      "expected nz pages of [ny x nx] = " + shape_text({v.nz, v.ny, v.nx}) +
      " from volume.shape";
  for (size_t p = 0; p < pages.size(); ++p) {
    if (pages[p].depth() != CV_8U) {
      throw ScanError("truth '" + path.string() + "' page " +
                      std::to_string(p) + " holds " +
                      pixel_type_name(pages[p]) +
                      " pixels; store the labels as uint8");
    }
    if (pages[p].rows != v.ny || pages[p].cols != v.nx) {
      throw ScanError("truth '" + path.string() + "' page " +
                      std::to_string(p) + " is " + shape_text(pages[p]) +
                      ", " + expected + "; fix volume.shape or the truth");
    }
  }
  if (static_cast<int64_t>(pages.size()) != v.nz) {
    throw ScanError("truth '" + path.string() + "' has " +
                    std::to_string(pages.size()) + " pages, " + expected +
                    "; fix volume.shape or the truth");
  }
  std::vector<uint8_t> labels;
  labels.reserve(static_cast<size_t>(v.voxel_count()));
  for (const cv::Mat& page : pages) {
    cv::Mat continuous = page.isContinuous() ? page : page.clone();
    labels.insert(labels.end(), continuous.ptr<uint8_t>(),
                  continuous.ptr<uint8_t>() + continuous.total());
  }
  const size_t materials = h.materials.size();
  for (size_t k = 0; k < labels.size(); ++k) {
    if (labels[k] >= materials) {
      const size_t plane = static_cast<size_t>(v.ny * v.nx);
      const size_t slice = k / plane, row = (k % plane) / v.nx,
                   col = k % static_cast<size_t>(v.nx);
      throw ScanError("truth '" + path.string() + "' has label " +
                      std::to_string(labels[k]) + " at (slice " +
                      std::to_string(slice) + ", row " + std::to_string(row) +
                      ", col " + std::to_string(col) + ") but only " +
                      std::to_string(materials) +
                      " materials are listed (labels 0.." +
                      std::to_string(materials - 1) +
                      "); add the material or fix the labels");
    }
  }
  return labels;
}

// ---------------------------------------------------------------------------
// Writing.

// scan.json text for people as well as parsers: objects indented, keys in
// the order of docs/scan_format.md, lists of numbers (a vector row, a shape)
// on one line. Numbers use nlohmann's shortest round-trip form.
int key_rank(const std::string& key) {
  static const char* kOrder[] = {
      "geometry", "volume", "materials", "data", "truth",
      "type", "detector", "rows", "cols", "spacing_mm", "angles_rad",
      "source_origin_mm", "origin_detector_mm", "vectors",
      "shape", "voxel_mm", "name", "mu_per_mm",
      "kind", "projections", "flat", "dark", "saturation_counts"};
  const int n = static_cast<int>(sizeof(kOrder) / sizeof(kOrder[0]));
  for (int k = 0; k < n; ++k) {
    if (key == kOrder[k]) return k;
  }
  return n;
}

void format_json(const json& value, int depth, std::string& out) {
  const std::string pad(static_cast<size_t>(2 * (depth + 1)), ' ');
  const std::string close_pad(static_cast<size_t>(2 * depth), ' ');
  if (value.is_object() && !value.empty()) {
    std::vector<std::string> keys;
    for (const auto& item : value.items()) keys.push_back(item.key());
    std::stable_sort(keys.begin(), keys.end(),
                     [](const std::string& a, const std::string& b) {
                       return key_rank(a) < key_rank(b);
                     });
    out += "{\n";
    for (size_t k = 0; k < keys.size(); ++k) {
      out += pad + json(keys[k]).dump() + ": ";
      format_json(value.at(keys[k]), depth + 1, out);
      out += k + 1 < keys.size() ? ",\n" : "\n";
    }
    out += close_pad + "}";
  } else if (value.is_array() && !value.empty()) {
    const bool flat =
        std::all_of(value.begin(), value.end(),
                    [](const json& v) { return v.is_primitive(); });
    if (flat) {
      out += "[";
      for (size_t k = 0; k < value.size(); ++k) {
        out += (k ? ", " : "") + value[k].dump();
      }
      out += "]";
      return;
    }
    out += "[\n";
    for (size_t k = 0; k < value.size(); ++k) {
      out += pad;
      format_json(value[k], depth + 1, out);
      out += k + 1 < value.size() ? ",\n" : "\n";
    }
    out += close_pad + "]";
  } else {
    out += value.dump();
  }
}

// n pages [rows x cols] viewing values (float, uint16_t or uint8_t), not
// copying them.
template <typename T>
std::vector<cv::Mat> pages_of(const std::vector<T>& values, int64_t n,
                              int64_t rows, int64_t cols) {
  std::vector<cv::Mat> pages;
  for (int64_t p = 0; p < n; ++p) {
    pages.emplace_back(static_cast<int>(rows), static_cast<int>(cols), cv::DataType<T>::type,
                       const_cast<T*>(values.data() + p * rows * cols));
  }
  return pages;
}

// 2D: one page [n_proj x cols]; 3D: n_proj pages [rows x cols].
template <typename T>
std::vector<cv::Mat> projection_pages(const std::vector<T>& values,
                                      const recon::ProjectionGeometry& g) {
  const int64_t n = g.projection_count();
  return recon::is_2d(g.type) ? pages_of(values, 1, n, g.cols)
                              : pages_of(values, n, g.rows, g.cols);
}

void check_size(size_t found, int64_t expected, const std::string& what,
                const std::string& layout) {
  if (found != static_cast<size_t>(expected)) {
    throw std::invalid_argument(what + " has " + std::to_string(found) +
                                " values but the header needs " + layout +
                                " = " + std::to_string(expected));
  }
}

// Fills default file names and checks the header by round-tripping it
// through scan.json, and the truth labels against the materials. Touches no
// file.
void prepare_header(ScanHeader& header, const std::string& kind,
                    const std::vector<uint8_t>& truth) {
  header.data_kind = kind;
  if (header.projections.empty()) header.projections = "projections.tif";
  if (kind == "intensity") {
    if (header.flat.empty()) header.flat = "flat.tif";
    if (header.dark.empty()) header.dark = "dark.tif";
  } else {
    header.flat.clear();
    header.dark.clear();
    header.saturation_counts = std::numeric_limits<double>::infinity();
  }
  if (truth.empty()) {
    header.truth.clear();
  } else if (header.truth.empty()) {
    header.truth = "truth.tif";
  }
  try {
    parse_scan_header(to_json(header));
  } catch (const ScanError& e) {
    throw std::invalid_argument(std::string("write_scan_folder: the header "
                                            "is not a valid scan: ") +
                                e.what());
  }
  if (!truth.empty()) {
    check_size(truth.size(), header.volume.voxel_count(), "truth",
               "nz x ny x nx");
    for (uint8_t label : truth) {
      if (label >= header.materials.size()) {
        throw std::invalid_argument(
            "truth has label " + std::to_string(label) + " but only " +
            std::to_string(header.materials.size()) +
            " materials are listed; add the material or fix the labels");
      }
    }
  }
}

// Creates the scan folder and the folders its files go in.
void prepare_folder(const fs::path& folder, const ScanHeader& header) {
  std::error_code ec;
  fs::create_directories(folder, ec);
  if (ec) {
    throw std::runtime_error("cannot create scan folder '" + folder.string() +
                             "': " + ec.message() +
                             "; check the path and its permissions");
  }
  for (const std::string& name :
       {header.projections, header.flat, header.dark, header.truth}) {
    if (name.empty()) continue;
    const fs::path parent = (folder / name).parent_path();
    fs::create_directories(parent, ec);
    if (ec) {
      throw std::runtime_error("cannot create folder '" + parent.string() +
                               "': " + ec.message());
    }
    // What an earlier write killed midway (kill -9) left beside its files.
    remove_stale_temporaries(parent);
  }
}

// The data files of one scan write, replaced together. Each is written to a
// synced temporary file first, so a failure there (disk full) leaves the old
// scan as it was, scan.json included. Only when all are written does
// commit() remove the old scan.json and rename them into place, then write
// the new scan.json: a failure during the renames leaves no scan.json, so a
// scan.json never pairs with half-replaced data. Temporaries not renamed
// are removed.
class StagedWrite {
 public:
  explicit StagedWrite(fs::path folder) : folder_(std::move(folder)) {}
  StagedWrite(const StagedWrite&) = delete;
  StagedWrite& operator=(const StagedWrite&) = delete;
  ~StagedWrite() {
    std::error_code ignored;
    for (size_t k = renamed_; k < files_.size(); ++k) fs::remove(files_[k].tmp, ignored);
  }

  void add(const std::string& name, const std::vector<cv::Mat>& pages) {
    const fs::path target = folder_ / name;
    files_.push_back({write_tiff_pages_temporary(target, pages), target});
  }

  void commit(const ScanHeader& header) {
    remove_durably(folder_ / kScanJson);
    for (; renamed_ < files_.size(); ++renamed_) {
      rename_durably(files_[renamed_].tmp, files_[renamed_].target);
    }
    std::string text;
    format_json(to_json(header), 0, text);
    write_text_atomic(folder_ / kScanJson, text + "\n");
  }

 private:
  struct File {
    fs::path tmp, target;
  };
  fs::path folder_;
  std::vector<File> files_;
  size_t renamed_ = 0;
};

void stage_truth(StagedWrite& write, const ScanHeader& header,
                 const std::vector<uint8_t>& truth) {
  if (truth.empty()) return;
  const recon::VolumeGeometry& v = header.volume;
  write.add(header.truth, pages_of(truth, v.nz, v.ny, v.nx));
}

}  // namespace

// ---------------------------------------------------------------------------

ScanHeader parse_scan_header(const json& scan_json) {
  if (!scan_json.is_object()) {
    throw ScanError("scan.json must hold a JSON object with geometry, "
                    "volume, materials and data; found " + show(scan_json));
  }
  check_keys(scan_json, "",
             {"geometry", "volume", "materials", "data", "truth"});
  ScanHeader header;
  header.geometry = parse_geometry(scan_json, header.circular);
  header.volume = parse_volume(scan_json, header.geometry.type);
  header.materials = parse_materials(scan_json);
  parse_data(scan_json, header);
  if (!header.projection_indices.empty() &&
      header.projection_indices.size() != header.geometry.vectors.size()) {
    throw ScanError("data.projection_indices has " + std::to_string(header.projection_indices.size()) +
                    " entries but the geometry has " + std::to_string(header.geometry.vectors.size()) +
                    " projections; give one frame index per projection, or remove the key");
  }
  if (const json* truth = find(scan_json, "truth")) {
    if (!truth->is_null()) {
      header.truth = nonempty_string(*truth, "truth",
                                     "a uint8 label TIFF relative to the "
                                     "scan folder");
    }
  }
  return header;
}

json to_json(const ScanHeader& header) {
  const recon::ProjectionGeometry& g = header.geometry;
  const bool two_d = recon::is_2d(g.type);
  json geometry;
  geometry["type"] = recon::to_string(g.type);
  geometry["detector"]["cols"] = g.cols;
  if (!two_d) geometry["detector"]["rows"] = g.rows;
  json vectors = json::array();
  for (size_t p = 0; p < g.vectors.size(); ++p) {
    const recon::ProjectionVector& v = g.vectors[p];
    if (two_d) {
      if (v[2] != 0 || v[5] != 0 || v[8] != 0 || v[9] != 0 || v[10] != 0 ||
          v[11] != 1) {
        throw std::invalid_argument(
            "projection " + std::to_string(p) + " of a " +
            recon::to_string(g.type) + " geometry leaves the z = 0 plane "
            "(2D vectors need zero z components and v = (0, 0, 1)); use a "
            "3D geometry type");
      }
      vectors.push_back({v[0], v[1], v[3], v[4], v[6], v[7]});
    } else {
      vectors.push_back(json(std::vector<double>(v.begin(), v.end())));
    }
  }
  geometry["vectors"] = std::move(vectors);

  const recon::VolumeGeometry& vol = header.volume;
  json volume;
  if (two_d) {
    volume["shape"] = {vol.ny, vol.nx};
    volume["voxel_mm"] = {vol.vy_mm, vol.vx_mm};
  } else {
    volume["shape"] = {vol.nz, vol.ny, vol.nx};
    volume["voxel_mm"] = {vol.vz_mm, vol.vy_mm, vol.vx_mm};
  }

  json materials = json::array();
  for (const recon::Material& m : header.materials) {
    materials.push_back({{"name", m.name}, {"mu_per_mm", m.mu_per_mm}});
  }

  json data;
  data["kind"] = header.data_kind;
  data["projections"] = header.projections;
  if (!header.projection_indices.empty()) data["projection_indices"] = header.projection_indices;
  if (header.data_kind == "intensity") {
    data["flat"] = header.flat;
    data["dark"] = header.dark;
    if (std::isfinite(header.saturation_counts)) {
      data["saturation_counts"] = header.saturation_counts;
    }
  }

  json out;
  out["geometry"] = std::move(geometry);
  out["volume"] = std::move(volume);
  out["materials"] = std::move(materials);
  out["data"] = std::move(data);
  if (!header.truth.empty()) out["truth"] = header.truth;
  return out;
}

json read_scan_json(const fs::path& folder) {
  std::error_code ec;
  if (!fs::exists(folder, ec)) {
    throw ScanError("scan folder '" + folder.string() +
                    "' does not exist; pass the folder that holds scan.json");
  }
  if (!fs::is_directory(folder, ec)) {
    throw ScanError("'" + folder.string() + "' is not a folder; pass the "
                    "scan folder that holds scan.json, not a file");
  }
  const fs::path json_path = folder / kScanJson;
  if (!fs::is_regular_file(json_path, ec)) {
    throw ScanError("scan folder '" + folder.string() + "' has no scan.json; "
                    "a scan folder needs scan.json describing geometry, "
                    "volume, materials and data (docs/scan_format.md)");
  }
  std::ifstream in(json_path);
  if (!in) {
    throw ScanError("cannot open '" + json_path.string() +
                    "'; check its permissions");
  }
  json content;
  try {
    content = json::parse(in);
  } catch (const json::parse_error& e) {
    throw ScanError("'" + json_path.string() + "' is not valid JSON: " +
                    e.what() + "; fix the syntax");
  } catch (const json::exception& e) {
    // Valid syntax the parser cannot hold, e.g. 1e999 (out_of_range.406).
    throw ScanError("'" + json_path.string() + "' cannot be read: " + e.what() +
                    "; fix the value it names (numbers must fit in a double, "
                    "about 1.8e308)");
  }
  return content;
}

ScanHeader parse_scan_header_of(const fs::path& folder, const json& content) {
  try {
    return parse_scan_header(content);
  } catch (const ScanError& e) {
    throw ScanError((folder / kScanJson).string() + ": " + e.what());
  }
}

Scan read_scan_folder(const fs::path& folder, preprocessing::RayWeights ray_weights) {
  Scan scan;
  scan.header = parse_scan_header_of(folder, read_scan_json(folder));
  const ScanHeader& h = scan.header;
  const recon::ProjectionGeometry& g = h.geometry;

  std::vector<float> values = read_projections(folder / h.projections, g);
  const size_t total = values.size();
  scan.tau.resize(total);
  scan.weights.resize(total);
  preprocessing::CorrectionOptions options;
  options.ray_weights = ray_weights;
  if (h.data_kind == "log") {
    scan.invalid = preprocessing::mask_log(values.data(), total,
                                           scan.tau.data(),
                                           scan.weights.data(), options);
  } else {
    const std::vector<float> flat =
        read_reference(folder / h.flat, "data.flat", g, h.saturation_counts);
    const std::vector<float> dark =
        read_reference(folder / h.dark, "data.dark", g, h.saturation_counts);
    options.saturation_counts = h.saturation_counts;
    const size_t frame = flat.size();
    options.min_open_beam = preprocessing::open_beam_floor(dark.data(), flat.data(), frame);
    for (size_t offset = 0; offset < total; offset += frame) {
      scan.invalid += preprocessing::correct_intensity(
          values.data() + offset, dark.data(), flat.data(), frame,
          scan.tau.data() + offset, scan.weights.data() + offset, options);
    }
  }
  if (!h.truth.empty()) scan.truth = read_truth(folder / h.truth, h);
  return scan;
}

void write_scan_folder(const fs::path& folder, ScanHeader header,
                       const LogProjections& data,
                       const std::vector<uint8_t>& truth) {
  prepare_header(header, "log", truth);
  const recon::ProjectionGeometry& g = header.geometry;
  check_size(data.tau.size(), g.ray_count(), "LogProjections.tau",
             "n_proj x rows x cols");
  prepare_folder(folder, header);
  StagedWrite write(folder);
  write.add(header.projections, projection_pages(data.tau, g));
  stage_truth(write, header, truth);
  write.commit(header);
}

void write_scan_folder(const fs::path& folder, ScanHeader header,
                       const IntensityProjections& data,
                       const std::vector<uint8_t>& truth) {
  prepare_header(header, "intensity", truth);
  const recon::ProjectionGeometry& g = header.geometry;
  check_size(data.counts.size(), g.ray_count(), "IntensityProjections.counts",
             "n_proj x rows x cols");
  check_size(data.flat.size(), g.rows * g.cols, "IntensityProjections.flat",
             "rows x cols");
  check_size(data.dark.size(), g.rows * g.cols, "IntensityProjections.dark",
             "rows x cols");
  prepare_folder(folder, header);
  StagedWrite write(folder);
  write.add(header.projections, projection_pages(data.counts, g));
  const int64_t frame_rows = recon::is_2d(g.type) ? 1 : g.rows;
  write.add(header.flat, pages_of(data.flat, 1, frame_rows, g.cols));
  write.add(header.dark, pages_of(data.dark, 1, frame_rows, g.cols));
  stage_truth(write, header, truth);
  write.commit(header);
}

}  // namespace dxct::storage
