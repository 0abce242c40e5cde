// The HTC2022 .mat reader and importer on small synthetic files written with
// libmatio in the challenge's struct layout, and on malformed ones.
#include "storage/import/htc2022_import.h"

#include <cmath>
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>

#include "storage/scan_folder.h"
#include "tests/support/htc2022_mat_writer.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::storage {
namespace {

namespace fs = std::filesystem;
using test_support::HtcMat;
using test_support::MatValue;

class Htc2022Import : public test_support::TempDirTest {
 protected:
  // The message of the ImportError that reading `m` throws.
  std::string error_of(const HtcMat& m) {
    const fs::path p = dir_ / "bad.mat";
    m.write(p);
    try {
      read_htc2022_sinogram(p);
    } catch (const ImportError& e) {
      return e.what();
    }
    ADD_FAILURE() << "no ImportError";
    return "";
  }
  const std::vector<double> angles6_{0, 30, 60, 90, 120, 150};
};

TEST_F(Htc2022Import, ReadsSinogramRowsAsAnglesAndColumnsAsDetectors) {
  const fs::path p = dir_ / "htc2022_x_full.mat";
  HtcMat::valid(6, 8, angles6_).write(p);
  const auto d = read_htc2022_sinogram(p);
  EXPECT_EQ(d.struct_name, "CtDataFull");
  ASSERT_EQ(d.angles, 6);
  ASSERT_EQ(d.detectors, 8);
  for (int64_t a = 0; a < 6; ++a)
    for (int64_t j = 0; j < 8; ++j) EXPECT_EQ(d.sinogram[a * 8 + j], a * 100.0 + j);
  EXPECT_EQ(d.angles_deg, angles6_);
  EXPECT_DOUBLE_EQ(d.source_origin_mm, 410.66);
  EXPECT_NEAR(d.origin_detector_mm(), 143.08, 1e-9);
  EXPECT_NEAR(d.detector_pitch_mm(), 0.2, 1e-6);
}

TEST_F(Htc2022Import, ReadsLimitedStruct) {
  HtcMat m = HtcMat::valid(3, 4, {10, 10.5, 11});
  m.struct_name = "CtDataLimited";
  const fs::path p = dir_ / "htc2022_x_limited.mat";
  m.write(p);
  const auto d = read_htc2022_sinogram(p);
  EXPECT_EQ(d.struct_name, "CtDataLimited");
  EXPECT_EQ(d.angles_deg, (std::vector<double>{10, 10.5, 11}));
}

TEST_F(Htc2022Import, ScanHeaderIsTheAstraFanflatGeometryInMillimetres) {
  const fs::path p = dir_ / "a.mat";
  HtcMat::valid(6, 8, angles6_).write(p);
  const auto d = read_htc2022_sinogram(p);
  const auto h = htc2022_scan_header(d, htc2022_builtin_materials().materials, 16);
  EXPECT_EQ(h.geometry.type, recon::GeometryType::fan2d);
  EXPECT_EQ(h.geometry.cols, 8);
  ASSERT_EQ(h.geometry.projection_count(), 6);
  EXPECT_EQ(h.volume.ny, 16);
  EXPECT_EQ(h.volume.nx, 16);
  EXPECT_DOUBLE_EQ(h.volume.vx_mm, d.effective_pixel_mm);
  EXPECT_EQ(h.data_kind, "log");
  // Angle 0: source at (0, -SO), detector centre at (0, OD), u along +x.
  const auto& v0 = h.geometry.vectors[0];
  EXPECT_NEAR(v0[0], 0, 1e-9);
  EXPECT_NEAR(v0[1], -410.66, 1e-9);
  EXPECT_NEAR(v0[4], 143.08, 1e-9);
  EXPECT_NEAR(v0[6], d.detector_pitch_mm(), 1e-12);
  EXPECT_NEAR(v0[7], 0, 1e-12);
  // Angle 90 degrees: source at (SO, 0).
  const auto& v3 = h.geometry.vectors[3];
  EXPECT_NEAR(v3[0], 410.66, 1e-9);
  EXPECT_NEAR(v3[1], 0, 1e-9);
}

TEST_F(Htc2022Import, ReadsLabelImagesRowMajor) {
  const fs::path p = dir_ / "seg.mat";
  // 3 x 4, not symmetric: label 1 only in row 0, column 3.
  std::vector<uint8_t> labels(12, 0);
  labels[0 * 4 + 3] = 1;
  labels[2 * 4 + 0] = 2;
  test_support::write_mat_labels(p, "reconFullFbpSeg", 3, 4, labels, false);
  const auto img = read_mat_labels(p);
  EXPECT_EQ(img.ny, 3);
  EXPECT_EQ(img.nx, 4);
  EXPECT_EQ(img.labels, labels);
  const fs::path q = dir_ / "logical.mat";
  std::vector<uint8_t> binary(12, 0);
  binary[1 * 4 + 2] = 1;
  test_support::write_mat_labels(q, "reconFullFbpSeg", 3, 4, binary, true);
  EXPECT_EQ(read_mat_labels(q, "reconFullFbpSeg").labels, binary);
  EXPECT_THROW(read_mat_labels(q, "other"), ImportError);
}

TEST_F(Htc2022Import, FindsTheSegmentationByName) {
  std::ofstream(dir_ / "htc2022_ta_full.mat") << "x";
  std::ofstream(dir_ / "htc2022_ta_full_recon_fbp_seg.mat") << "x";
  std::ofstream(dir_ / "htc2022_01a_limited.mat") << "x";
  std::ofstream(dir_ / "htc2022_01a_recon_fbp_seg.mat") << "x";
  std::ofstream(dir_ / "htc2022_zz_full.mat") << "x";
  EXPECT_EQ(find_htc2022_segmentation(dir_ / "htc2022_ta_full.mat"),
            dir_ / "htc2022_ta_full_recon_fbp_seg.mat");
  EXPECT_EQ(find_htc2022_segmentation(dir_ / "htc2022_01a_limited.mat"),
            dir_ / "htc2022_01a_recon_fbp_seg.mat");
  EXPECT_FALSE(find_htc2022_segmentation(dir_ / "htc2022_zz_full.mat").has_value());
}

TEST_F(Htc2022Import, RefusesMissingFieldsNamingThem) {
  for (const char* field : {"angles", "distanceSourceOrigin", "distanceSourceDetector",
                            "geometricMagnification", "effectivePixelSizePost", "numDetectorsPost"}) {
    HtcMat m = HtcMat::valid(6, 8, angles6_);
    m.parameters.erase(field);
    EXPECT_NE(error_of(m).find(std::string("CtDataFull.parameters.") + field), std::string::npos) << field;
  }
  HtcMat no_sino = HtcMat::valid(6, 8, angles6_);
  no_sino.top.erase("sinogram");
  EXPECT_NE(error_of(no_sino).find("missing field CtDataFull.sinogram"), std::string::npos);
  HtcMat no_params = HtcMat::valid(6, 8, angles6_);
  no_params.with_parameters = false;
  EXPECT_NE(error_of(no_params).find("missing field CtDataFull.parameters"), std::string::npos);
}

TEST_F(Htc2022Import, RefusesWrongTypes) {
  HtcMat m = HtcMat::valid(6, 8, angles6_);
  m.parameters["angles"] = MatValue::string("0:0.5:360");
  const std::string e = error_of(m);
  EXPECT_NE(e.find("parameters.angles"), std::string::npos) << e;
  EXPECT_NE(e.find("char"), std::string::npos) << e;

  HtcMat s = HtcMat::valid(6, 8, angles6_);
  s.top["sinogram"] = MatValue::string("none");
  EXPECT_NE(error_of(s).find("CtDataFull.sinogram must be a real numeric array"), std::string::npos);

  HtcMat p = HtcMat::valid(6, 8, angles6_);
  p.parameters_is_value = true;
  p.parameters_override = MatValue::scalar(1);
  EXPECT_NE(error_of(p).find("CtDataFull.parameters must be a 1 x 1 struct"), std::string::npos);

  HtcMat d = HtcMat::valid(6, 8, angles6_);
  d.parameters["distanceSourceOrigin"] = MatValue::row({1, 2});
  EXPECT_NE(error_of(d).find("distanceSourceOrigin must be a scalar"), std::string::npos);
}

TEST_F(Htc2022Import, RefusesWrongSizesAndValues) {
  HtcMat a = HtcMat::valid(6, 8, {0, 30, 60, 90, 120});
  EXPECT_NE(error_of(a).find("parameters.angles must be a vector of 6 angles"), std::string::npos);
  HtcMat n = HtcMat::valid(6, 8, angles6_);
  n.parameters["numDetectorsPost"] = MatValue::scalar(9);
  EXPECT_NE(error_of(n).find("numDetectorsPost (9"), std::string::npos);
  HtcMat m = HtcMat::valid(6, 8, angles6_);
  m.parameters["geometricMagnification"] = MatValue::scalar(2.0);
  EXPECT_NE(error_of(m).find("geometricMagnification"), std::string::npos);
  HtcMat z = HtcMat::valid(6, 8, angles6_);
  z.parameters["effectivePixelSizePost"] = MatValue::scalar(0);
  EXPECT_NE(error_of(z).find("effectivePixelSizePost must be > 0"), std::string::npos);
  HtcMat e = HtcMat::valid(6, 8, angles6_);
  e.top["sinogram"] = MatValue::matrix(0, 8, {});
  EXPECT_NE(error_of(e).find("sinogram must be a non-empty 2D matrix"), std::string::npos);
  HtcMat nan = HtcMat::valid(6, 8, angles6_);
  nan.parameters["distanceSourceDetector"] = MatValue::scalar(std::nan(""));
  EXPECT_NE(error_of(nan).find("distanceSourceDetector must be finite"), std::string::npos);
}

TEST_F(Htc2022Import, RefusesFilesWithoutTheStructOrNotMat) {
  const fs::path text = dir_ / "text.mat";
  std::ofstream(text) << "not a mat file\n";
  EXPECT_THROW(read_htc2022_sinogram(text), ImportError);
  EXPECT_THROW(read_htc2022_sinogram(dir_ / "missing.mat"), ImportError);
  const fs::path other = dir_ / "other.mat";
  test_support::write_mat_labels(other, "someImage", 2, 2, {0, 1, 1, 0});
  try {
    read_htc2022_sinogram(other);
    FAIL();
  } catch (const ImportError& e) {
    EXPECT_NE(std::string(e.what()).find("someImage"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("CtDataFull"), std::string::npos) << e.what();
  }
}

TEST_F(Htc2022Import, ImportWritesAScanFolderWithTruthAndKeepsNegativeDepths) {
  const int64_t na = 6, nd = 8, n = 4;
  std::vector<double> sino(na * nd, 0.5);
  sino[3] = -0.01;  // the real data dips below 0 next to the object
  const fs::path input = dir_ / "htc2022_q_full.mat";
  HtcMat::valid(na, nd, angles6_, sino).write(input);
  std::vector<uint8_t> seg(n * n, 0);
  seg[0 * n + 3] = 1;
  seg[1 * n + 1] = 1;
  test_support::write_mat_labels(dir_ / "htc2022_q_full_recon_fbp_seg.mat", "reconFullFbpSeg", n, n, seg);
  Htc2022ImportOptions o;
  o.input = input;
  o.out = dir_ / "scan";
  o.volume_size = n;
  const auto r = import_htc2022(o);
  EXPECT_EQ(r.negative_values, 1);
  ASSERT_TRUE(r.truth.has_value());
  const Scan scan = read_scan_folder(o.out);
  EXPECT_EQ(scan.truth, seg);
  ASSERT_EQ(scan.tau.size(), sino.size());
  EXPECT_FLOAT_EQ(scan.tau[3], -0.01f);
  EXPECT_EQ(scan.weights[3], 1.0f);
  EXPECT_TRUE(fs::exists(o.out / "import.json"));
  EXPECT_EQ(scan.header.materials.size(), 2u);

  // A segmentation of the wrong size, or one found where none was asked for.
  o.volume_size = 5;
  o.out = dir_ / "scan5";
  EXPECT_THROW(import_htc2022(o), ImportError);
  EXPECT_FALSE(fs::exists(o.out / "scan.json"));
  o.find_truth = false;
  import_htc2022(o);
  EXPECT_TRUE(read_scan_folder(o.out).truth.empty());

  // Materials that list the object first would give the segmentation's
  // labels the other meaning: refused, naming the fix.
  o.volume_size = n;
  o.find_truth = true;
  o.out = dir_ / "swapped";
  o.materials = dir_ / "swapped.json";
  std::ofstream(*o.materials) << R"({"materials": [{"name": "acrylic", "mu_per_mm": 0.04},
                                                   {"name": "air", "mu_per_mm": 0}]})";
  try {
    import_htc2022(o);
    ADD_FAILURE() << "swapped materials accepted";
  } catch (const ImportError& e) {
    EXPECT_NE(std::string(e.what()).find("list the background (air) first"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(o.out / "scan.json"));
}

TEST_F(Htc2022Import, BeamHardeningNeedsCoefficients) {
  const fs::path input = dir_ / "x.mat";
  HtcMat::valid(6, 8, angles6_).write(input);
  const fs::path materials = dir_ / "m.json";
  std::ofstream(materials) << R"({"materials": [{"name": "air", "mu_per_mm": 0},
                                                {"name": "acrylic", "mu_per_mm": 0.04}]})";
  Htc2022ImportOptions o;
  o.input = input;
  o.out = dir_ / "scan";
  o.volume_size = 4;
  o.materials = materials;
  o.beam_hardening = true;
  EXPECT_THROW(import_htc2022(o), ImportError);
  std::ofstream(materials) << R"({"materials": [{"name": "air", "mu_per_mm": 0},
                                                {"name": "acrylic", "mu_per_mm": 0.04}],
                                  "beam_hardening": {"coefficients": [2.0]}})";
  import_htc2022(o);
  const Scan scan = read_scan_folder(o.out);
  EXPECT_FLOAT_EQ(scan.tau[1 * 8 + 2], 2.0f * 102.0f);
  EXPECT_DOUBLE_EQ(scan.header.materials[1].mu_per_mm, 0.04);
}

TEST_F(Htc2022Import, MaterialFiles) {
  const char* source = std::getenv("DXCT_SOURCE_DIR");
  ASSERT_NE(source, nullptr);
  const auto shipped = read_material_file(fs::path(source) / "configs/materials/htc2022.json");
  const auto builtin = htc2022_builtin_materials();
  ASSERT_EQ(shipped.materials.size(), builtin.materials.size());
  for (size_t k = 0; k < builtin.materials.size(); ++k) {
    EXPECT_EQ(shipped.materials[k].name, builtin.materials[k].name);
    EXPECT_DOUBLE_EQ(shipped.materials[k].mu_per_mm, builtin.materials[k].mu_per_mm);
  }
  EXPECT_EQ(shipped.beam_hardening, builtin.beam_hardening);

  const fs::path bad = dir_ / "bad.json";
  std::ofstream(bad) << R"({"materials": [{"name": "air", "mu_per_mm": 0}], "extra": 1})";
  try {
    read_material_file(bad);
    FAIL();
  } catch (const ImportError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown key 'extra'"), std::string::npos);
  }
  std::ofstream(bad) << R"({"materials": [{"name": "air", "mu_per_mm": 0}]})";
  EXPECT_THROW(read_material_file(bad), ImportError);  // fewer than two
  std::ofstream(bad) << R"({"calibration": {}})";
  EXPECT_THROW(read_material_file(bad), ImportError);
}

}  // namespace
}  // namespace dxct::storage
