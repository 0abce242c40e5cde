// Writes small synthetic HTC2022-style .mat files with libmatio for the tests
// (the same struct layout as the challenge's files: CtDataFull /
// CtDataLimited with sinogram and parameters), and malformed variants.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <matio.h>

namespace dxct::test_support {

// A MATLAB value: a real double matrix (rows x cols, given row-major and
// stored column-major as MATLAB does), or a char string.
struct MatValue {
  size_t rows = 1, cols = 1;
  std::vector<double> row_major;
  std::string text;  // used when is_text
  bool is_text = false;

  static MatValue scalar(double v) { return {1, 1, {v}, "", false}; }
  static MatValue row(const std::vector<double>& v) { return {1, v.size(), v, "", false}; }
  static MatValue matrix(size_t r, size_t c, const std::vector<double>& v) { return {r, c, v, "", false}; }
  static MatValue string(const std::string& s) { return {1, s.size(), {}, s, true}; }
};

inline matvar_t* make_matvar(const std::string& name, const MatValue& v) {
  size_t dims[2] = {v.rows, v.cols};
  if (v.is_text) {
    return Mat_VarCreate(name.c_str(), MAT_C_CHAR, MAT_T_UTF8, 2, dims,
                         const_cast<char*>(v.text.data()), 0);
  }
  std::vector<double> col_major(v.rows * v.cols);
  for (size_t r = 0; r < v.rows; ++r)
    for (size_t c = 0; c < v.cols; ++c) col_major[r + c * v.rows] = v.row_major[r * v.cols + c];
  return Mat_VarCreate(name.c_str(), MAT_C_DOUBLE, MAT_T_DOUBLE, 2, dims, col_major.data(), 0);
}

// A struct {fields...} built from name -> value maps (nested one level:
// "parameters" is given separately).
struct HtcMat {
  std::string struct_name = "CtDataFull";
  std::map<std::string, MatValue> top;         // e.g. sinogram, type
  std::map<std::string, MatValue> parameters;  // e.g. angles, distances
  bool with_parameters = true;
  MatValue parameters_override;  // used when parameters_is_value
  bool parameters_is_value = false;

  // A valid file: n_angles x n_det sinogram value(a, d) = a * 100 + d (or
  // the given values), angles in degrees, the real challenge distances.
  static HtcMat valid(int64_t n_angles, int64_t n_det, const std::vector<double>& angles_deg,
                      std::vector<double> sinogram = {}) {
    HtcMat m;
    if (sinogram.empty()) {
      sinogram.resize(n_angles * n_det);
      for (int64_t a = 0; a < n_angles; ++a)
        for (int64_t d = 0; d < n_det; ++d) sinogram[a * n_det + d] = a * 100.0 + d;
    }
    m.top["type"] = MatValue::string("2d");
    m.top["sinogram"] = MatValue::matrix(n_angles, n_det, sinogram);
    const double so = 410.66, sd = 553.74, eff = 0.1483223173330444;
    m.parameters["projectName"] = MatValue::string("synthetic");
    m.parameters["distanceSourceOrigin"] = MatValue::scalar(so);
    m.parameters["distanceSourceDetector"] = MatValue::scalar(sd);
    m.parameters["geometricMagnification"] = MatValue::scalar(sd / so);
    m.parameters["angles"] = MatValue::row(angles_deg);
    m.parameters["effectivePixelSizePost"] = MatValue::scalar(eff);
    m.parameters["pixelSizePost"] = MatValue::scalar(eff * sd / so);
    m.parameters["numDetectorsPost"] = MatValue::scalar(static_cast<double>(n_det));
    return m;
  }

  void write(const std::filesystem::path& path) const {
    mat_t* file = Mat_CreateVer(path.string().c_str(), nullptr, MAT_FT_MAT5);
    if (!file) throw std::runtime_error("cannot create " + path.string());
    std::vector<std::string> names;
    for (const auto& [k, v] : top) names.push_back(k);
    if (with_parameters) names.push_back("parameters");
    std::vector<const char*> fields;
    for (const auto& n : names) fields.push_back(n.c_str());
    fields.push_back(nullptr);
    size_t one[2] = {1, 1};
    matvar_t* s = Mat_VarCreateStruct2(struct_name.c_str(), 2, one, fields.data());
    for (const auto& [k, v] : top) Mat_VarSetStructFieldByName(s, k.c_str(), 0, make_matvar(k, v));
    if (with_parameters) {
      if (parameters_is_value) {
        Mat_VarSetStructFieldByName(s, "parameters", 0, make_matvar("parameters", parameters_override));
      } else {
        std::vector<std::string> pnames;
        for (const auto& [k, v] : parameters) pnames.push_back(k);
        std::vector<const char*> pfields;
        for (const auto& n : pnames) pfields.push_back(n.c_str());
        pfields.push_back(nullptr);
        matvar_t* p = Mat_VarCreateStruct2("parameters", 2, one, pfields.data());
        for (const auto& [k, v] : parameters) Mat_VarSetStructFieldByName(p, k.c_str(), 0, make_matvar(k, v));
        Mat_VarSetStructFieldByName(s, "parameters", 0, p);
      }
    }
    const int rc = Mat_VarWrite(file, s, MAT_COMPRESSION_ZLIB);
    Mat_VarFree(s);
    Mat_Close(file);
    if (rc != 0) throw std::runtime_error("cannot write " + path.string());
  }
};

// A label image (rows x cols, row-major) as variable `name`, stored as
// MATLAB uint8 (logical when asked) in column-major order.
inline void write_mat_labels(const std::filesystem::path& path, const std::string& name, size_t rows,
                             size_t cols, const std::vector<uint8_t>& row_major, bool logical = true) {
  mat_t* file = Mat_CreateVer(path.string().c_str(), nullptr, MAT_FT_MAT5);
  if (!file) throw std::runtime_error("cannot create " + path.string());
  std::vector<uint8_t> col_major(rows * cols);
  for (size_t r = 0; r < rows; ++r)
    for (size_t c = 0; c < cols; ++c) col_major[r + c * rows] = row_major[r * cols + c];
  size_t dims[2] = {rows, cols};
  matvar_t* v = Mat_VarCreate(name.c_str(), MAT_C_UINT8, MAT_T_UINT8, 2, dims, col_major.data(),
                              logical ? MAT_F_LOGICAL : 0);
  const int rc = Mat_VarWrite(file, v, MAT_COMPRESSION_ZLIB);
  Mat_VarFree(v);
  Mat_Close(file);
  if (rc != 0) throw std::runtime_error("cannot write " + path.string());
}

}  // namespace dxct::test_support
