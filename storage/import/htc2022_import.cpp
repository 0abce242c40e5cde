#include "storage/import/htc2022_import.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <memory>
#include <sstream>

#include <matio.h>
#include <nlohmann/json.hpp>

#include "preprocessing/beam_hardening.h"
#include "storage/atomic_file.h"

namespace dxct::storage {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct MatFileCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct MatVarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatFile = std::unique_ptr<mat_t, MatFileCloser>;
using MatVar = std::unique_ptr<matvar_t, MatVarFreer>;

MatFile open_mat(const fs::path& path) {
  if (!fs::exists(path)) throw ImportError("'" + path.string() + "' does not exist");
  // matio prints its own diagnostics to stderr; ours name the file and field.
  Mat_LogInitFunc("dxct", [](int, char*) {});
  MatFile file(Mat_Open(path.string().c_str(), MAT_ACC_RDONLY));
  if (!file) {
    throw ImportError("'" + path.string() + "' is not a MATLAB .mat file that libmatio can read");
  }
  return file;
}

std::vector<std::string> variable_names(mat_t* file) {
  std::vector<std::string> names;
  size_t n = 0;
  char** dir = Mat_GetDir(file, &n);
  for (size_t i = 0; dir && i < n; ++i) names.emplace_back(dir[i]);
  return names;
}

std::string join(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out.empty() ? "none" : out;
}

std::string class_name(const matvar_t* v) {
  switch (v->class_type) {
    case MAT_C_EMPTY: return "an empty array";
    case MAT_C_CELL: return "a cell array";
    case MAT_C_STRUCT: return "a struct";
    case MAT_C_OBJECT: return "an object";
    case MAT_C_CHAR: return "a char array";
    case MAT_C_SPARSE: return "a sparse array";
    case MAT_C_DOUBLE: return "double";
    case MAT_C_SINGLE: return "single";
    case MAT_C_INT8: return "int8";
    case MAT_C_UINT8: return v->isLogical ? "logical" : "uint8";
    case MAT_C_INT16: return "int16";
    case MAT_C_UINT16: return "uint16";
    case MAT_C_INT32: return "int32";
    case MAT_C_UINT32: return "uint32";
    case MAT_C_INT64: return "int64";
    case MAT_C_UINT64: return "uint64";
    default: return "an unsupported class";
  }
}

size_t element_count(const matvar_t* v) {
  size_t n = 1;
  for (int d = 0; d < v->rank; ++d) n *= v->dims[d];
  return n;
}

std::string dims_text(const matvar_t* v) {
  std::string s;
  for (int d = 0; d < v->rank; ++d) s += (d ? " x " : "") + std::to_string(v->dims[d]);
  return s;
}

// The elements of a real numeric array as doubles, in MATLAB's column-major
// order. `where` names the field for the error message.
std::vector<double> numeric_values(const matvar_t* v, const std::string& where) {
  if (v->isComplex) throw ImportError(where + " must be real, found a complex array");
  const size_t n = element_count(v);
  if (n > 0 && v->data == nullptr) throw ImportError(where + " has no data");
  std::vector<double> out(n);
  auto copy = [&](auto* p) {
    for (size_t i = 0; i < n; ++i) out[i] = static_cast<double>(p[i]);
  };
  switch (v->class_type) {
    case MAT_C_DOUBLE: copy(static_cast<const double*>(v->data)); break;
    case MAT_C_SINGLE: copy(static_cast<const float*>(v->data)); break;
    case MAT_C_INT8: copy(static_cast<const int8_t*>(v->data)); break;
    case MAT_C_UINT8: copy(static_cast<const uint8_t*>(v->data)); break;
    case MAT_C_INT16: copy(static_cast<const int16_t*>(v->data)); break;
    case MAT_C_UINT16: copy(static_cast<const uint16_t*>(v->data)); break;
    case MAT_C_INT32: copy(static_cast<const int32_t*>(v->data)); break;
    case MAT_C_UINT32: copy(static_cast<const uint32_t*>(v->data)); break;
    case MAT_C_INT64: copy(static_cast<const int64_t*>(v->data)); break;
    case MAT_C_UINT64: copy(static_cast<const uint64_t*>(v->data)); break;
    default:
      throw ImportError(where + " must be a real numeric array, found " + class_name(v));
  }
  return out;
}

matvar_t* field_of(matvar_t* parent, const char* name, const std::string& where) {
  matvar_t* f = Mat_VarGetStructFieldByName(parent, name, 0);
  if (!f) throw ImportError("missing field " + where + "." + name);
  return f;
}

matvar_t* struct_field(matvar_t* parent, const char* name, const std::string& where) {
  matvar_t* f = field_of(parent, name, where);
  if (f->class_type != MAT_C_STRUCT || element_count(f) != 1) {
    throw ImportError(where + "." + name + " must be a 1 x 1 struct, found " + class_name(f) +
                      " of " + dims_text(f));
  }
  return f;
}

double scalar_field(matvar_t* parent, const char* name, const std::string& where) {
  const std::string full = where + "." + name;
  matvar_t* f = field_of(parent, name, where);
  const auto values = numeric_values(f, full);
  if (values.size() != 1) {
    throw ImportError(full + " must be a scalar, found " + dims_text(f) + " elements");
  }
  if (!std::isfinite(values[0])) throw ImportError(full + " must be finite");
  return values[0];
}

double positive_field(matvar_t* parent, const char* name, const std::string& where) {
  const double v = scalar_field(parent, name, where);
  if (!(v > 0)) {
    throw ImportError(where + "." + name + " must be > 0, found " + std::to_string(v));
  }
  return v;
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw ImportError("cannot read '" + path.string() + "'");
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

Htc2022Sinogram read_htc2022_sinogram(const fs::path& mat_file) {
  const MatFile file = open_mat(mat_file);
  const std::string where0 = "'" + mat_file.string() + "': ";
  Htc2022Sinogram out;
  MatVar top;
  for (const char* name : {"CtDataFull", "CtDataLimited"}) {
    top.reset(Mat_VarRead(file.get(), name));
    if (top) {
      out.struct_name = name;
      break;
    }
  }
  if (!top) {
    throw ImportError(where0 + "no struct CtDataFull or CtDataLimited (variables found: " +
                      join(variable_names(file.get())) + ")");
  }
  const std::string w = out.struct_name;
  try {
    if (top->class_type != MAT_C_STRUCT || element_count(top.get()) != 1) {
      throw ImportError(w + " must be a 1 x 1 struct, found " + class_name(top.get()) + " of " +
                        dims_text(top.get()));
    }
    matvar_t* sino = field_of(top.get(), "sinogram", w);
    if (sino->rank != 2 || sino->dims[0] == 0 || sino->dims[1] == 0) {
      throw ImportError(w + ".sinogram must be a non-empty 2D matrix [angles x detectors], found " +
                        dims_text(sino));
    }
    const auto column_major = numeric_values(sino, w + ".sinogram");
    out.angles = static_cast<int64_t>(sino->dims[0]);
    out.detectors = static_cast<int64_t>(sino->dims[1]);
    out.sinogram.resize(column_major.size());
    for (int64_t a = 0; a < out.angles; ++a) {
      for (int64_t d = 0; d < out.detectors; ++d) {
        out.sinogram[a * out.detectors + d] = column_major[a + d * out.angles];
      }
    }

    const std::string wp = w + ".parameters";
    matvar_t* params = struct_field(top.get(), "parameters", w);
    matvar_t* angles = field_of(params, "angles", wp);
    out.angles_deg = numeric_values(angles, wp + ".angles");
    if (angles->rank != 2 || std::min(angles->dims[0], angles->dims[1]) != 1 ||
        static_cast<int64_t>(out.angles_deg.size()) != out.angles) {
      throw ImportError(wp + ".angles must be a vector of " + std::to_string(out.angles) +
                        " angles (one per sinogram row), found " + dims_text(angles));
    }
    for (double a : out.angles_deg) {
      if (!std::isfinite(a)) throw ImportError(wp + ".angles must be finite");
    }
    out.source_origin_mm = positive_field(params, "distanceSourceOrigin", wp);
    out.source_detector_mm = positive_field(params, "distanceSourceDetector", wp);
    if (!(out.source_detector_mm > out.source_origin_mm)) {
      throw ImportError(wp + ".distanceSourceDetector (" + std::to_string(out.source_detector_mm) +
                        ") must exceed distanceSourceOrigin (" +
                        std::to_string(out.source_origin_mm) + ")");
    }
    out.magnification = positive_field(params, "geometricMagnification", wp);
    const double expected_m = out.source_detector_mm / out.source_origin_mm;
    if (std::abs(out.magnification - expected_m) > 1e-3 * expected_m) {
      throw ImportError(wp + ".geometricMagnification (" + std::to_string(out.magnification) +
                        ") does not equal distanceSourceDetector / distanceSourceOrigin (" +
                        std::to_string(expected_m) + ")");
    }
    out.effective_pixel_mm = positive_field(params, "effectivePixelSizePost", wp);
    const double n_det = scalar_field(params, "numDetectorsPost", wp);
    if (n_det != static_cast<double>(out.detectors)) {
      throw ImportError(wp + ".numDetectorsPost (" + std::to_string(n_det) +
                        ") does not match the sinogram's " + std::to_string(out.detectors) +
                        " columns");
    }
    if (Mat_VarGetStructFieldByName(params, "pixelSizePost", 0)) {
      const double pitch = positive_field(params, "pixelSizePost", wp);
      if (std::abs(pitch - out.detector_pitch_mm()) > 1e-3 * pitch) {
        throw ImportError(wp + ".pixelSizePost (" + std::to_string(pitch) +
                          ") does not equal geometricMagnification * effectivePixelSizePost (" +
                          std::to_string(out.detector_pitch_mm()) + ")");
      }
    }
  } catch (const ImportError& e) {
    throw ImportError(where0 + e.what());
  }
  return out;
}

LabelImage read_mat_labels(const fs::path& mat_file, const std::string& name) {
  const MatFile file = open_mat(mat_file);
  const std::string where0 = "'" + mat_file.string() + "': ";
  MatVar var;
  if (!name.empty()) {
    var.reset(Mat_VarRead(file.get(), name.c_str()));
    if (!var) {
      throw ImportError(where0 + "no variable " + name + " (variables found: " +
                        join(variable_names(file.get())) + ")");
    }
  } else {
    const auto names = variable_names(file.get());
    if (names.size() != 1) {
      throw ImportError(where0 + "expected one label image variable, found " + join(names));
    }
    var.reset(Mat_VarRead(file.get(), names[0].c_str()));
    if (!var) throw ImportError(where0 + "cannot read variable " + names[0]);
  }
  const std::string w = where0 + var->name;
  if (var->rank != 2 || var->dims[0] == 0 || var->dims[1] == 0) {
    throw ImportError(w + " must be a non-empty 2D matrix, found " + dims_text(var.get()));
  }
  const auto values = numeric_values(var.get(), w);
  LabelImage out;
  out.ny = static_cast<int64_t>(var->dims[0]);
  out.nx = static_cast<int64_t>(var->dims[1]);
  out.labels.resize(values.size());
  for (int64_t r = 0; r < out.ny; ++r) {
    for (int64_t c = 0; c < out.nx; ++c) {
      const double v = values[r + c * out.ny];
      if (!(v >= 0 && v < 256 && v == std::floor(v))) {
        throw ImportError(w + " must hold integer labels 0..255, found " + std::to_string(v) +
                          " at (" + std::to_string(r + 1) + ", " + std::to_string(c + 1) + ")");
      }
      out.labels[r * out.nx + c] = static_cast<uint8_t>(v);
    }
  }
  return out;
}

std::optional<fs::path> find_htc2022_segmentation(const fs::path& mat_file) {
  std::string base = mat_file.stem().string();
  for (const std::string& suffix : {std::string("_full"), std::string("_limited")}) {
    if (base.size() > suffix.size() && base.compare(base.size() - suffix.size(), suffix.size(), suffix) == 0) {
      base.resize(base.size() - suffix.size());
      break;
    }
  }
  for (const std::string& candidate : {base + "_full_recon_fbp_seg.mat", base + std::string("_recon_fbp_seg.mat")}) {
    const fs::path p = mat_file.parent_path() / candidate;
    if (fs::exists(p)) return p;
  }
  return std::nullopt;
}

MaterialFile read_material_file(const fs::path& path) {
  json j;
  try {
    j = json::parse(read_text(path));
  } catch (const json::parse_error& e) {
    throw ImportError("'" + path.string() + "' is not valid JSON: " + e.what());
  }
  const std::string w = "'" + path.string() + "': ";
  if (!j.is_object()) throw ImportError(w + "must be a JSON object");
  for (const auto& item : j.items()) {
    if (item.key() != "materials" && item.key() != "calibration" && item.key() != "beam_hardening") {
      throw ImportError(w + "unknown key '" + item.key() +
                        "'; allowed: materials, calibration, beam_hardening");
    }
  }
  if (!j.contains("materials") || !j["materials"].is_array()) {
    throw ImportError(w + "needs a list \"materials\" of {\"name\", \"mu_per_mm\"}");
  }
  MaterialFile out;
  for (const auto& m : j["materials"]) {
    if (!m.is_object() || !m.contains("name") || !m["name"].is_string() || !m.contains("mu_per_mm") ||
        !m["mu_per_mm"].is_number()) {
      throw ImportError(w + "every material needs a string \"name\" and a number \"mu_per_mm\"");
    }
    out.materials.push_back({m["name"].get<std::string>(), m["mu_per_mm"].get<double>()});
  }
  try {
    recon::validate_materials(out.materials);
  } catch (const std::invalid_argument& e) {
    throw ImportError(w + e.what());
  }
  if (j.contains("beam_hardening")) {
    const auto& b = j["beam_hardening"];
    if (!b.is_object() || !b.contains("coefficients") || !b["coefficients"].is_array()) {
      throw ImportError(w + "beam_hardening needs a list \"coefficients\" [c1, c2, ...]");
    }
    for (const auto& c : b["coefficients"]) {
      if (!c.is_number()) throw ImportError(w + "beam_hardening.coefficients must be numbers");
      out.beam_hardening.push_back(c.get<double>());
    }
    if (b.contains("tau_max")) {
      if (!b["tau_max"].is_number() || !(b["tau_max"].get<double>() > 0)) {
        throw ImportError(w + "beam_hardening.tau_max must be a number > 0 (the largest depth fitted)");
      }
      out.beam_hardening_tau_max = b["tau_max"].get<double>();
    }
  }
  return out;
}

MaterialFile htc2022_builtin_materials() {
  MaterialFile m;
  // dxct calibrate on the solid disc's full scan (docs/calibration.md).
  m.materials = {{"air", 0.0}, {"acrylic", 0.03271374325760356}};
  m.beam_hardening = {0.7622642349870988, 0.017259502531638993, 0.05071329414600036};
  return m;
}

ScanHeader htc2022_scan_header(const Htc2022Sinogram& data,
                               const std::vector<recon::Material>& materials,
                               int64_t volume_size) {
  if (volume_size <= 0) throw ImportError("the volume size must be positive");
  recon::CircularGeometry c;
  c.type = recon::GeometryType::fan2d;
  c.cols = data.detectors;
  c.spacing_u_mm = data.detector_pitch_mm();
  c.source_origin_mm = data.source_origin_mm;
  c.origin_detector_mm = data.origin_detector_mm();
  for (double a : data.angles_deg) c.angles_rad.push_back(a * M_PI / 180.0);
  ScanHeader h;
  h.geometry = recon::expand(c);
  h.volume.nz = 1;
  h.volume.ny = h.volume.nx = volume_size;
  h.volume.vy_mm = h.volume.vx_mm = data.effective_pixel_mm;
  h.materials = materials;
  h.data_kind = "log";
  h.projections = "projections.tif";
  return h;
}

Htc2022ImportResult import_htc2022(const Htc2022ImportOptions& o) {
  const Htc2022Sinogram data = read_htc2022_sinogram(o.input);
  const MaterialFile materials = o.materials ? read_material_file(*o.materials) : htc2022_builtin_materials();
  if (o.beam_hardening && materials.beam_hardening.empty()) {
    throw ImportError("beam-hardening linearization asked for, but the materials file has no "
                      "beam_hardening.coefficients (run dxct calibrate with --beam-hardening)");
  }
  Htc2022ImportResult result;
  result.header = htc2022_scan_header(data, materials.materials, o.volume_size);
  result.truth = o.truth;
  if (!result.truth && o.find_truth) result.truth = find_htc2022_segmentation(o.input);
  std::vector<uint8_t> truth;
  if (result.truth) {
    // The segmentations label the background 0 and the object 1.
    if (materials.materials.size() >= 2 &&
        !(materials.materials[0].mu_per_mm < materials.materials[1].mu_per_mm)) {
      throw ImportError("the HTC2022 segmentation labels the background 0 and the object 1, but the materials list '" +
                        materials.materials[0].name + "' (mu " + std::to_string(materials.materials[0].mu_per_mm) +
                        ") before '" + materials.materials[1].name + "' (mu " +
                        std::to_string(materials.materials[1].mu_per_mm) +
                        "): list the background (air) first");
    }
    const LabelImage seg = read_mat_labels(*result.truth);
    if (seg.ny != o.volume_size || seg.nx != o.volume_size) {
      throw ImportError("'" + result.truth->string() + "': the segmentation is " +
                        std::to_string(seg.ny) + " x " + std::to_string(seg.nx) +
                        ", the volume " + std::to_string(o.volume_size) + " x " +
                        std::to_string(o.volume_size));
    }
    for (uint8_t l : seg.labels) {
      if (l >= materials.materials.size()) {
        throw ImportError("'" + result.truth->string() + "': label " + std::to_string(l) +
                          " but only " + std::to_string(materials.materials.size()) + " materials");
      }
    }
    truth = seg.labels;
    result.header.truth = "truth.tif";
  }
  LogProjections log;
  log.tau.resize(data.sinogram.size());
  for (size_t i = 0; i < data.sinogram.size(); ++i) {
    log.tau[i] = static_cast<float>(data.sinogram[i]);
    if (data.sinogram[i] < 0) ++result.negative_values;
  }
  if (o.beam_hardening) {
    preprocessing::linearize_beam_hardening(log.tau.data(), log.tau.size(), materials.beam_hardening,
                                            materials.beam_hardening_tau_max);
  }

  json provenance{{"source", fs::absolute(o.input).string()},
                  {"struct", data.struct_name},
                  {"angles", data.angles},
                  {"detectors", data.detectors},
                  {"distanceSourceOrigin_mm", data.source_origin_mm},
                  {"distanceSourceDetector_mm", data.source_detector_mm},
                  {"geometricMagnification", data.magnification},
                  {"effectivePixelSizePost_mm", data.effective_pixel_mm},
                  {"negative_optical_depths", result.negative_values},
                  {"materials", o.materials ? fs::absolute(*o.materials).string() : "built in (configs/materials/htc2022.json)"},
                  {"beam_hardening", o.beam_hardening ? json(materials.beam_hardening) : json(nullptr)}};
  if (result.truth) provenance["truth"] = fs::absolute(*result.truth).string();
  write_scan_folder(o.out, result.header, log, truth);
  write_text_atomic(o.out / "import.json", provenance.dump(2) + "\n");
  return result;
}

}  // namespace dxct::storage
