#include "storage/import/nexus_import.h"

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "recon/geometry/material_labels.h"
#include "storage/atomic_file.h"
#include "storage/tiff_io.h"

namespace dxct::storage {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

const std::string kEntry = "entry1/tomo_entry";
const std::string kData = kEntry + "/data/data";
const std::string kFix = " (files written by CIL's NEXUSDataWriter have it; re-export the data with "
                         "cil.io.NEXUSDataWriter)";

// One owned HDF5 identifier, closed with its own H5?close.
class Handle {
 public:
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  ~Handle() {
    if (id_ >= 0) close_(id_);
  }
  hid_t get() const { return id_; }
  explicit operator bool() const { return id_ >= 0; }

 private:
  hid_t id_;
  herr_t (*close_)(hid_t);
};

// HDF5 prints its error stack to stderr by default; our messages say it.
void silence_hdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

Handle open_file(const fs::path& path) {
  silence_hdf5();
  if (!fs::exists(path)) throw ImportError("'" + path.string() + "' does not exist");
  if (H5Fis_hdf5(path.c_str()) <= 0) {
    throw ImportError("'" + path.string() + "' is not an HDF5 (NeXus) file");
  }
  Handle f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!f) throw ImportError("cannot open '" + path.string() + "' with libhdf5");
  return f;
}

// Whether every component of a slash-separated path exists.
bool has_link(hid_t file, const std::string& path) {
  size_t pos = 0;
  while (true) {
    pos = path.find('/', pos + 1);
    const std::string prefix = path.substr(0, pos);
    if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    if (pos == std::string::npos) return true;
  }
}

Handle open_dataset(hid_t file, const std::string& path, const std::string& why = kFix) {
  if (!has_link(file, path)) throw ImportError("missing dataset " + path + why);
  H5O_info_t info;
  if (H5Oget_info_by_name(file, path.c_str(), &info, H5P_DEFAULT) < 0 || info.type != H5O_TYPE_DATASET) {
    throw ImportError(path + " must be a dataset, found a group");
  }
  Handle d(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!d) throw ImportError("cannot open dataset " + path);
  return d;
}

std::vector<hsize_t> dims_of(hid_t dataset) {
  Handle space(H5Dget_space(dataset), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  std::vector<hsize_t> dims(std::max(rank, 0));
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims;
}

std::string dims_text(const std::vector<hsize_t>& dims) {
  if (dims.empty()) return "a scalar";
  std::ostringstream s;
  s << "shape (";
  for (size_t i = 0; i < dims.size(); ++i) s << (i ? ", " : "") << dims[i];
  s << ")";
  return s.str();
}

std::string class_name(H5T_class_t c) {
  switch (c) {
    case H5T_INTEGER: return "integer";
    case H5T_FLOAT: return "float";
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ARRAY: return "array";
    default: return "non-numeric";
  }
}

bool is_numeric(hid_t type) {
  const H5T_class_t c = H5Tget_class(type);
  return c == H5T_INTEGER || c == H5T_FLOAT;
}

void require_numeric(hid_t dataset, const std::string& path) {
  Handle type(H5Dget_type(dataset), H5Tclose);
  if (!is_numeric(type.get())) {
    throw ImportError(path + " must hold numbers, found " + class_name(H5Tget_class(type.get())) + " data");
  }
}

// A 1D numeric dataset, converted to double by libhdf5.
std::vector<double> read_vector(hid_t file, const std::string& path, hsize_t expected,
                                const std::string& what) {
  const Handle d = open_dataset(file, path);
  require_numeric(d.get(), path);
  const auto dims = dims_of(d.get());
  if (dims.size() != 1 || dims[0] != expected) {
    throw ImportError(path + " must be a vector of " + std::to_string(expected) + " " + what + ", found " +
                      dims_text(dims));
  }
  std::vector<double> out(expected);
  if (H5Dread(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0) {
    throw ImportError("cannot read " + path);
  }
  for (double v : out) {
    if (!std::isfinite(v)) throw ImportError(path + " must be finite, found " + std::to_string(v));
  }
  return out;
}

std::array<double, 2> read_xy(hid_t file, const std::string& path) {
  const auto v = read_vector(file, path, 2, "coordinates (x, y)");
  return {v[0], v[1]};
}

std::optional<Handle> open_attribute(hid_t object, const std::string& name) {
  if (H5Aexists(object, name.c_str()) <= 0) return std::nullopt;
  Handle a(H5Aopen(object, name.c_str(), H5P_DEFAULT), H5Aclose);
  if (!a) return std::nullopt;
  return a;
}

std::optional<std::string> string_attribute(hid_t object, const std::string& name, const std::string& where) {
  auto a = open_attribute(object, name);
  if (!a) return std::nullopt;
  Handle type(H5Aget_type(a->get()), H5Tclose);
  if (H5Tget_class(type.get()) != H5T_STRING) {
    throw ImportError(where + "@" + name + " must be a string, found " + class_name(H5Tget_class(type.get())));
  }
  Handle space(H5Aget_space(a->get()), H5Sclose);
  if (H5Sget_simple_extent_npoints(space.get()) != 1) {
    throw ImportError(where + "@" + name + " must be one string");
  }
  if (H5Tis_variable_str(type.get()) > 0) {
    char* text = nullptr;
    if (H5Aread(a->get(), type.get(), &text) < 0 || !text) throw ImportError("cannot read " + where + "@" + name);
    std::string out(text);
    H5free_memory(text);
    return out;
  }
  std::string out(H5Tget_size(type.get()), '\0');
  if (H5Aread(a->get(), type.get(), out.data()) < 0) throw ImportError("cannot read " + where + "@" + name);
  out.resize(std::strlen(out.c_str()));
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

std::optional<double> number_attribute(hid_t object, const std::string& name, const std::string& where) {
  auto a = open_attribute(object, name);
  if (!a) return std::nullopt;
  Handle type(H5Aget_type(a->get()), H5Tclose);
  Handle space(H5Aget_space(a->get()), H5Sclose);
  if (!is_numeric(type.get()) || H5Sget_simple_extent_npoints(space.get()) != 1) {
    throw ImportError(where + "@" + name + " must be one number, found " +
                      class_name(H5Tget_class(type.get())));
  }
  double v = 0;
  if (H5Aread(a->get(), H5T_NATIVE_DOUBLE, &v) < 0) throw ImportError("cannot read " + where + "@" + name);
  if (!std::isfinite(v)) throw ImportError(where + "@" + name + " must be finite");
  return v;
}

std::string required_string(hid_t object, const std::string& name, const std::string& where) {
  auto v = string_attribute(object, name, where);
  if (!v) throw ImportError("missing attribute " + where + "@" + name + kFix);
  return *v;
}

double required_number(hid_t object, const std::string& name, const std::string& where) {
  auto v = number_attribute(object, name, where);
  if (!v) throw ImportError("missing attribute " + where + "@" + name + kFix);
  return *v;
}

double positive_number(hid_t object, const std::string& name, const std::string& where) {
  const double v = required_number(object, name, where);
  if (!(v > 0)) throw ImportError(where + "@" + name + " must be > 0, found " + std::to_string(v));
  return v;
}

void require_data_type(hid_t data, const std::string& expected) {
  const std::string t = required_string(data, "data_type", kData);
  if (t != expected) {
    throw ImportError(kData + "@data_type is '" + t + "', expected '" + expected + "' (" +
                      (expected == "ImageData" ? "give a reconstruction, e.g. FBP_pre_scan.nxs"
                                               : "give projections, e.g. data_72.nxs") +
                      ")");
  }
}

// The dimension labels dim0, dim1, ... (CIL writes them for every array).
std::vector<std::string> dimension_labels(hid_t data, size_t rank) {
  std::vector<std::string> labels;
  for (size_t i = 0; i < rank; ++i) {
    labels.push_back(required_string(data, "dim" + std::to_string(i), kData));
  }
  return labels;
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s;
}

template <class F>
auto with_file_name(const fs::path& file, F&& f) {
  try {
    return f();
  } catch (const ImportError& e) {
    const std::string what = e.what();
    const std::string prefix = "'" + file.string() + "'";
    if (what.rfind(prefix, 0) == 0) throw;
    throw ImportError(prefix + ": " + what);
  }
}

std::array<double, 2> rotate(const std::array<double, 2>& p, double a) {
  return {std::cos(a) * p[0] - std::sin(a) * p[1], std::sin(a) * p[0] + std::cos(a) * p[1]};
}

}  // namespace

NexusAcquisition read_nexus_acquisition(const fs::path& file, int64_t frame) {
  const Handle f = open_file(file);
  return with_file_name(file, [&] {
    NexusAcquisition out;
    const Handle data = open_dataset(f.get(), kData);
    require_data_type(data.get(), "AcquisitionData");
    const std::string dimension = required_string(data.get(), "dimension", kData);
    if (dimension != "2D") {
      throw ImportError(kData + "@dimension is '" + dimension + "'; only 2D acquisitions (one detector row) "
                        "can be imported (reslice 3D data to one row first)");
    }
    out.geometry = required_string(data.get(), "geometry", kData);
    if (out.geometry != "cone" && out.geometry != "parallel") {
      throw ImportError(kData + "@geometry is '" + out.geometry + "'; use one of: cone, parallel");
    }
    require_numeric(data.get(), kData);
    const auto dims = dims_of(data.get());
    if (dims.size() != 2 && dims.size() != 3) {
      throw ImportError(kData + " must be [channel][angle][horizontal] or [angle][horizontal], found " +
                        dims_text(dims));
    }
    const auto labels = dimension_labels(data.get(), dims.size());
    const std::vector<std::string> expected =
        dims.size() == 3 ? std::vector<std::string>{"channel", "angle", "horizontal"}
                         : std::vector<std::string>{"angle", "horizontal"};
    if (labels != expected) {
      throw ImportError(kData + " has dimensions (" + join(labels) + "), expected (" + join(expected) +
                        "); reorder with CIL's reorder() before writing");
    }
    out.channels = dims.size() == 3 ? static_cast<int64_t>(dims[0]) : 1;
    out.angles = static_cast<int64_t>(dims[dims.size() - 2]);
    out.detectors = static_cast<int64_t>(dims.back());
    if (out.angles == 0 || out.detectors == 0 || out.channels == 0) {
      throw ImportError(kData + " is empty: " + dims_text(dims));
    }
    if (const auto n = number_attribute(data.get(), "num_channels", kData); n && *n != out.channels) {
      throw ImportError(kData + "@num_channels (" + std::to_string(*n) + ") does not match the " +
                        std::to_string(out.channels) + " channels of the data");
    }
    const double n_pixels = required_number(data.get(), "num_pixels_h", kData);
    if (n_pixels != out.detectors) {
      throw ImportError(kData + "@num_pixels_h (" + std::to_string(n_pixels) + ") does not match the " +
                        std::to_string(out.detectors) + " detector pixels of the data");
    }
    out.pixel_size_mm = positive_number(data.get(), "pixel_size_h", kData);
    out.panel_origin = string_attribute(data.get(), "panel_origin", kData).value_or("bottom-left");
    if (out.panel_origin != "bottom-left" && out.panel_origin != "bottom-right" &&
        out.panel_origin != "top-left" && out.panel_origin != "top-right") {
      throw ImportError(kData + "@panel_origin is '" + out.panel_origin +
                        "'; use one of: bottom-left, bottom-right, top-left, top-right");
    }
    if (frame < 0 || frame >= out.channels) {
      throw ImportError("frame " + std::to_string(frame) + " does not exist: " + kData + " has " +
                        std::to_string(out.channels) + " channels (frames 0.." +
                        std::to_string(out.channels - 1) + ")");
    }
    out.frame = frame;

    const std::string angles_path = kEntry + "/config/angles";
    const auto angles = read_vector(f.get(), angles_path, out.angles, "angles (one per projection)");
    const Handle angles_ds = open_dataset(f.get(), angles_path);
    const std::string unit = string_attribute(angles_ds.get(), "angle_unit", angles_path).value_or("degree");
    if (unit != "radian" && unit != "degree") {
      throw ImportError(angles_path + "@angle_unit is '" + unit + "'; use one of: radian, degree");
    }
    const double initial = number_attribute(angles_ds.get(), "initial_angle", angles_path).value_or(0.0);
    const double to_rad = unit == "degree" ? M_PI / 180.0 : 1.0;
    for (double a : angles) out.angles_rad.push_back((a + initial) * to_rad);

    if (out.geometry == "cone") {
      out.source_position_mm = read_xy(f.get(), kEntry + "/config/source/position");
    } else {
      out.ray_direction = read_xy(f.get(), kEntry + "/config/ray/direction");
    }
    out.detector_position_mm = read_xy(f.get(), kEntry + "/config/detector/position");
    const std::string dir_row = kEntry + "/config/detector/direction_row";
    out.detector_direction_x = has_link(f.get(), dir_row) && !has_link(f.get(), kEntry + "/config/detector/direction_x")
                                   ? read_xy(f.get(), dir_row)
                                   : read_xy(f.get(), kEntry + "/config/detector/direction_x");
    const double len = std::hypot(out.detector_direction_x[0], out.detector_direction_x[1]);
    if (!(len > 0)) throw ImportError(kEntry + "/config/detector/direction_x must not be zero");
    for (double& c : out.detector_direction_x) c /= len;
    out.rotation_axis_position_mm = read_xy(f.get(), kEntry + "/config/rotation_axis/position");

    // Only the requested channel: a hyperslab [frame][0..angles)[0..detectors).
    out.data.resize(static_cast<size_t>(out.angles * out.detectors));
    Handle file_space(H5Dget_space(data.get()), H5Sclose);
    std::vector<hsize_t> start(dims.size(), 0), count(dims);
    if (dims.size() == 3) {
      start[0] = static_cast<hsize_t>(frame);
      count[0] = 1;
    }
    H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr);
    const hsize_t mem_dims[2] = {static_cast<hsize_t>(out.angles), static_cast<hsize_t>(out.detectors)};
    Handle mem_space(H5Screate_simple(2, mem_dims, nullptr), H5Sclose);
    if (H5Dread(data.get(), H5T_NATIVE_FLOAT, mem_space.get(), file_space.get(), H5P_DEFAULT, out.data.data()) < 0) {
      throw ImportError("cannot read " + kData + " (frame " + std::to_string(frame) + ")");
    }
    return out;
  });
}

NexusImage read_nexus_image(const fs::path& file) {
  const Handle f = open_file(file);
  return with_file_name(file, [&] {
    NexusImage out;
    const Handle data = open_dataset(f.get(), kData);
    require_data_type(data.get(), "ImageData");
    require_numeric(data.get(), kData);
    const auto dims = dims_of(data.get());
    if (dims.size() != 2) {
      throw ImportError(kData + " must be a 2D image [horizontal_y][horizontal_x], found " + dims_text(dims));
    }
    const auto labels = dimension_labels(data.get(), 2);
    if (labels != std::vector<std::string>{"horizontal_y", "horizontal_x"}) {
      throw ImportError(kData + " has dimensions (" + join(labels) +
                        "), expected (horizontal_y, horizontal_x)");
    }
    out.ny = static_cast<int64_t>(dims[0]);
    out.nx = static_cast<int64_t>(dims[1]);
    if (required_number(data.get(), "voxel_num_x", kData) != out.nx ||
        required_number(data.get(), "voxel_num_y", kData) != out.ny) {
      throw ImportError(kData + "@voxel_num_x / voxel_num_y do not match the image's " + dims_text(dims));
    }
    out.voxel_x_mm = positive_number(data.get(), "voxel_size_x", kData);
    out.voxel_y_mm = positive_number(data.get(), "voxel_size_y", kData);
    out.center_x_mm = number_attribute(data.get(), "center_x", kData).value_or(0.0);
    out.center_y_mm = number_attribute(data.get(), "center_y", kData).value_or(0.0);
    out.values.resize(static_cast<size_t>(out.ny * out.nx));
    if (H5Dread(data.get(), H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.values.data()) < 0) {
      throw ImportError("cannot read " + kData);
    }
    return out;
  });
}

recon::ProjectionGeometry nexus_projection_geometry(const NexusAcquisition& d) {
  const auto& axis = d.rotation_axis_position_mm;
  // Relative to the rotation axis, y negated (CIL -> ASTRA 2D).
  auto mirrored = [&](const std::array<double, 2>& p) -> std::array<double, 2> {
    return {p[0] - axis[0], -(p[1] - axis[1])};
  };
  const auto src = d.geometry == "cone" ? mirrored(d.source_position_mm)
                                        : std::array<double, 2>{d.ray_direction[0], -d.ray_direction[1]};
  const auto det = mirrored(d.detector_position_mm);
  const double sign = d.panel_origin.find("right") != std::string::npos ? -1.0 : 1.0;
  const std::array<double, 2> u{sign * d.pixel_size_mm * d.detector_direction_x[0],
                                -sign * d.pixel_size_mm * d.detector_direction_x[1]};
  recon::ProjectionGeometry g;
  g.type = d.geometry == "cone" ? recon::GeometryType::fan2d : recon::GeometryType::parallel2d;
  g.rows = 1;
  g.cols = d.detectors;
  for (double a : d.angles_rad) {
    const auto s = rotate(src, a), c = rotate(det, a), du = rotate(u, a);
    g.vectors.push_back({s[0], s[1], 0, c[0], c[1], 0, du[0], du[1], 0, 0, 0, 1});
  }
  g.validate();
  return g;
}

double nexus_magnification(const NexusAcquisition& d) {
  if (d.geometry != "cone") return 1.0;
  const auto& s = d.source_position_mm;
  const double sd = std::hypot(d.detector_position_mm[0] - s[0], d.detector_position_mm[1] - s[1]);
  const double so = std::hypot(d.rotation_axis_position_mm[0] - s[0], d.rotation_axis_position_mm[1] - s[1]);
  if (!(so > 0) || !(sd > so)) {
    throw ImportError("the source must lie outside the rotation axis and the detector beyond it (source-axis " +
                      std::to_string(so) + " mm, source-detector " + std::to_string(sd) + " mm)");
  }
  return sd / so;
}

std::vector<uint8_t> segment_at_midpoints(const std::vector<float>& values,
                                          const std::vector<recon::Material>& materials) {
  recon::validate_materials(materials);
  std::vector<double> mu;
  for (const recon::Material& m : materials) mu.push_back(m.mu_per_mm);
  std::vector<uint8_t> out(values.size());
  recon::labels_at_midpoints(values.data(), values.size(), mu, out.data());
  return out;
}

MaterialFile gel_phantom_builtin_materials() {
  MaterialFile m;
  // dxct calibrate-image on FBP_pre_scan.nxs (docs/gel_phantom.md).
  m.materials = {{"air", 0.0008737325203568127}, {"plastic", 0.029139073465586262}, {"gel", 0.04091520152575294}};
  return m;
}

NexusImportResult import_nexus(const NexusImportOptions& o) {
  const NexusAcquisition data = read_nexus_acquisition(o.input, o.frame);
  const MaterialFile materials = o.materials ? read_material_file(*o.materials) : gel_phantom_builtin_materials();
  NexusImportResult result;
  result.channels = data.channels;
  ScanHeader& h = result.header;
  h.geometry = nexus_projection_geometry(data);
  h.materials = materials.materials;
  h.data_kind = "log";
  h.projections = "projections.tif";
  h.volume.nz = 1;
  std::optional<NexusImage> reference;
  if (o.reference) {
    reference = read_nexus_image(*o.reference);
    if (reference->center_x_mm != 0 || reference->center_y_mm != 0) {
      throw ImportError("'" + o.reference->string() + "': " + kData + "@center_x / center_y must be 0 (a grid "
                        "centred on the rotation axis), found (" + std::to_string(reference->center_x_mm) + ", " +
                        std::to_string(reference->center_y_mm) + ")");
    }
    h.volume.ny = reference->ny;
    h.volume.nx = reference->nx;
    h.volume.vy_mm = reference->voxel_y_mm;
    h.volume.vx_mm = reference->voxel_x_mm;
  } else {
    if (o.volume_size <= 0) throw ImportError("the volume size must be positive");
    h.volume.ny = h.volume.nx = o.volume_size;
    h.volume.vy_mm = h.volume.vx_mm = o.voxel_mm.value_or(data.pixel_size_mm / nexus_magnification(data));
  }
  h.volume.validate();

  LogProjections log;
  log.tau = data.data;
  for (float t : log.tau) {
    if (t < 0) ++result.negative_values;
  }
  std::vector<uint8_t> truth;
  json provenance{{"source", fs::absolute(o.input).string()},
                  {"format", "CIL NEXUSDataWriter (NeXus/HDF5)"},
                  {"frame", data.frame},
                  {"channels", data.channels},
                  {"geometry", data.geometry},
                  {"angles", data.angles},
                  {"detectors", data.detectors},
                  {"pixel_size_h_mm", data.pixel_size_mm},
                  {"panel_origin", data.panel_origin},
                  {"source_position_mm", data.source_position_mm},
                  {"detector_position_mm", data.detector_position_mm},
                  {"detector_direction_x", data.detector_direction_x},
                  {"rotation_axis_position_mm", data.rotation_axis_position_mm},
                  {"negative_optical_depths", result.negative_values},
                  {"materials", o.materials ? fs::absolute(*o.materials).string()
                                            : "built in (configs/materials/gel_phantom.json)"}};
  fs::create_directories(o.out);
  if (reference) {
    truth = segment_at_midpoints(reference->values, h.materials);
    h.truth = "truth.tif";
    provenance["reference"] = fs::absolute(*o.reference).string();
    provenance["truth"] = "the reference thresholded at the midpoints between the materials' mu (not a ground truth)";
  }
  // An earlier import's reference.tif (a copy of its --reference) must not
  // sit beside this scan: it goes first, the new one comes after the scan.
  remove_durably(o.out / "reference.tif");
  write_scan_folder(o.out, h, log, truth);
  if (reference) {
    cv::Mat page(static_cast<int>(reference->ny), static_cast<int>(reference->nx), CV_32F,
                 const_cast<float*>(reference->values.data()));
    write_tiff_pages(o.out / "reference.tif", {page.clone()});
  } else {
    remove_durably(o.out / "truth.tif");  // an earlier import's, which scan.json no longer names
  }
  write_text_atomic(o.out / "import.json", provenance.dump(2) + "\n");
  return result;
}

}  // namespace dxct::storage
