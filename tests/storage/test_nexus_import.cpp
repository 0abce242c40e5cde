// The CIL NeXus (HDF5) reader and importer on small synthetic files that the
// tests write with libhdf5 in NEXUSDataWriter's layout, and on files with a
// dataset or attribute missing or malformed.
#include "storage/import/nexus_import.h"

#include <cmath>
#include <cstdlib>
#include <fstream>

#include <gtest/gtest.h>

#include "storage/scan_folder.h"
#include "storage/tiff_io.h"
#include "tests/support/nexus_writer.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::storage {
namespace {

namespace fs = std::filesystem;

using test_support::NexusFile;

// A reconstruction [ny][nx] with value(i, j) = i + 0.01 j.
void write_image(const fs::path& path, int64_t ny, int64_t nx, double voxel) {
  std::vector<float> v;
  for (int64_t i = 0; i < ny; ++i)
    for (int64_t j = 0; j < nx; ++j) v.push_back(static_cast<float>(i + 0.01 * j));
  test_support::write_nexus_image(path, ny, nx, voxel, v);
}

class NexusImport : public test_support::TempDirTest {
 protected:
  std::string error_of(const NexusFile& file, int64_t frame = 0) {
    const fs::path p = dir_ / "bad.nxs";
    file.write(p);
    try {
      read_nexus_acquisition(p, frame);
    } catch (const ImportError& e) {
      return e.what();
    }
    ADD_FAILURE() << "no ImportError";
    return "";
  }
};

TEST_F(NexusImport, ReadsTheRequestedFrameAndGeometry) {
  const fs::path p = dir_ / "scan.nxs";
  NexusFile().write(p);
  const auto d = read_nexus_acquisition(p, 2);
  EXPECT_EQ(d.geometry, "cone");
  EXPECT_EQ(d.channels, 3);
  ASSERT_EQ(d.angles, 4);
  ASSERT_EQ(d.detectors, 6);
  for (int64_t a = 0; a < 4; ++a)
    for (int64_t j = 0; j < 6; ++j) EXPECT_EQ(d.data[a * 6 + j], NexusFile::value(2, a, j));
  ASSERT_EQ(d.angles_rad.size(), 4u);
  EXPECT_NEAR(d.angles_rad[3], 2.0, 1e-6);
  EXPECT_FLOAT_EQ(d.source_position_mm[1], 100.0f);
  EXPECT_FLOAT_EQ(d.detector_position_mm[1], -200.0f);
  EXPECT_NEAR(d.pixel_size_mm, 0.4, 1e-6);
  EXPECT_NEAR(nexus_magnification(d), 3.0, 1e-9);
}

TEST_F(NexusImport, DegreesAreConverted) {
  NexusFile f;
  f.angle_unit = "degree";
  f.angles_rad = {0, 90, 180, 270};
  const fs::path p = dir_ / "deg.nxs";
  f.write(p);
  EXPECT_NEAR(read_nexus_acquisition(p).angles_rad[1], M_PI / 2, 1e-9);
}

// CIL's file (source at +y, detector at -y, bottom-left origin, direction
// (1, 0)) is dxct's circular fan geometry: source (sin a, -cos a) SO,
// detector (-sin a, cos a) OD, u = (cos a, sin a) du.
TEST_F(NexusImport, GeometryIsCilsAstraConversion) {
  const fs::path p = dir_ / "scan.nxs";
  NexusFile().write(p);
  const auto g = nexus_projection_geometry(read_nexus_acquisition(p));
  ASSERT_EQ(g.type, recon::GeometryType::fan2d);
  ASSERT_EQ(g.projection_count(), 4);
  for (int i = 0; i < 4; ++i) {
    const double a = NexusFile().angles_rad[i];
    const auto& v = g.vectors[i];
    EXPECT_NEAR(v[0], 100 * std::sin(a), 1e-4);
    EXPECT_NEAR(v[1], -100 * std::cos(a), 1e-4);
    EXPECT_NEAR(v[3], -200 * std::sin(a), 1e-4);
    EXPECT_NEAR(v[4], 200 * std::cos(a), 1e-4);
    EXPECT_NEAR(v[6], 0.4 * std::cos(a), 1e-6);
    EXPECT_NEAR(v[7], 0.4 * std::sin(a), 1e-6);
  }
}

TEST_F(NexusImport, PanelOriginOnTheRightReversesTheDetector) {
  NexusFile f;
  f.strings["panel_origin"] = "bottom-right";
  const fs::path p = dir_ / "right.nxs";
  f.write(p);
  const auto g = nexus_projection_geometry(read_nexus_acquisition(p));
  EXPECT_NEAR(g.vectors[0][6], -0.4, 1e-6);
}

TEST_F(NexusImport, OffsetRotationAxisIsTheOrigin) {
  NexusFile f;
  f.axis = {2.0f, 1.0f};
  f.source = {2.0f, 101.0f};
  f.detector = {2.0f, -199.0f};
  const fs::path p = dir_ / "axis.nxs";
  f.write(p);
  const auto g = nexus_projection_geometry(read_nexus_acquisition(p));
  EXPECT_NEAR(g.vectors[0][0], 0.0, 1e-5);
  EXPECT_NEAR(g.vectors[0][1], -100.0, 1e-4);
  EXPECT_NEAR(g.vectors[0][4], 200.0, 1e-4);
}

TEST_F(NexusImport, ImportWritesAScanFolderOnTheReferenceGrid) {
  const fs::path p = dir_ / "scan.nxs", ref = dir_ / "fbp.nxs", mat = dir_ / "m.json";
  NexusFile().write(p);
  write_image(ref, 5, 4, 0.25);
  {
    std::ofstream(mat) << R"({"materials": [{"name": "air", "mu_per_mm": 0}, {"name": "x", "mu_per_mm": 2}]})";
  }
  NexusImportOptions o;
  o.input = p;
  o.out = dir_ / "out";
  o.frame = 1;
  o.materials = mat;
  o.reference = ref;
  import_nexus(o);
  const Scan s = read_scan_folder(o.out);
  EXPECT_EQ(s.header.geometry.type, recon::GeometryType::fan2d);
  EXPECT_EQ(s.header.geometry.cols, 6);
  ASSERT_EQ(s.header.geometry.projection_count(), 4);
  EXPECT_NEAR(s.header.geometry.vectors[2][0], 100 * std::sin(1.0), 1e-4);
  EXPECT_EQ(s.header.volume.ny, 5);
  EXPECT_EQ(s.header.volume.nx, 4);
  EXPECT_NEAR(s.header.volume.vx_mm, 0.25, 1e-7);
  ASSERT_EQ(s.tau.size(), 24u);
  for (int64_t a = 0; a < 4; ++a)
    for (int64_t j = 0; j < 6; ++j) EXPECT_EQ(s.tau[a * 6 + j], NexusFile::value(1, a, j));
  // The reference is i + 0.01 j, the midpoint 1: row 0 is air, the rest x.
  ASSERT_EQ(s.truth.size(), 20u);
  for (int64_t i = 0; i < 5; ++i)
    for (int64_t j = 0; j < 4; ++j) EXPECT_EQ(s.truth[i * 4 + j], i == 0 ? 0 : 1) << i << ", " << j;
  const auto pages = read_tiff_pages(o.out / "reference.tif");
  ASSERT_EQ(pages.size(), 1u);
  EXPECT_FLOAT_EQ(pages[0].at<float>(3, 2), 3.02f);
  // Imported again without a reference: no earlier reference or truth stays
  // beside the new scan.
  o.reference.reset();
  import_nexus(o);
  EXPECT_FALSE(fs::exists(o.out / "reference.tif"));
  EXPECT_FALSE(fs::exists(o.out / "truth.tif"));
  EXPECT_TRUE(read_scan_folder(o.out).truth.empty());
}

// The truth's labels are the materials' indices in the file, whatever
// order the file lists them in: cuts between the mu in increasing order.
TEST_F(NexusImport, TruthLabelsFollowTheFilesOrderOfMaterials) {
  const std::vector<float> values{0.0f, 0.9f, 1.2f, 2.4f, 2.6f, 5.0f};
  const std::vector<recon::Material> sorted{{"air", 0}, {"plastic", 2}, {"gel", 3}};
  const std::vector<recon::Material> shuffled{{"gel", 3}, {"air", 0}, {"plastic", 2}};
  EXPECT_EQ(segment_at_midpoints(values, sorted), (std::vector<uint8_t>{0, 0, 1, 1, 2, 2}));
  EXPECT_EQ(segment_at_midpoints(values, shuffled), (std::vector<uint8_t>{1, 1, 2, 2, 0, 0}));
}

TEST_F(NexusImport, DefaultVoxelIsPixelOverMagnification) {
  const fs::path p = dir_ / "scan.nxs", mat = dir_ / "m.json";
  NexusFile().write(p);
  {
    std::ofstream(mat) << R"({"materials": [{"name": "air", "mu_per_mm": 0}, {"name": "x", "mu_per_mm": 2}]})";
  }
  NexusImportOptions o;
  o.input = p;
  o.out = dir_ / "out";
  o.materials = mat;
  o.volume_size = 8;
  const auto r = import_nexus(o);
  EXPECT_EQ(r.header.volume.nx, 8);
  EXPECT_NEAR(r.header.volume.vx_mm, 0.4 / 3, 1e-7);
}

TEST_F(NexusImport, RefusesAMissingDatasetNamingIt) {
  for (const std::string name : {"angles", "source/position", "detector/position", "rotation_axis/position"}) {
    NexusFile f;
    f.skip.insert(name);
    const std::string e = error_of(f);
    EXPECT_NE(e.find("missing dataset entry1/tomo_entry/config/" + name), std::string::npos) << e;
    EXPECT_NE(e.find("bad.nxs"), std::string::npos) << e;
  }
  NexusFile f;
  f.skip.insert("data");
  EXPECT_NE(error_of(f).find("missing dataset entry1/tomo_entry/data/data"), std::string::npos);
}

TEST_F(NexusImport, RefusesAMissingAttributeNamingIt) {
  for (const std::string name : {"data_type", "dimension", "geometry", "pixel_size_h", "num_pixels_h", "dim1"}) {
    NexusFile f;
    f.skip.insert(name);
    const std::string e = error_of(f);
    EXPECT_NE(e.find("missing attribute entry1/tomo_entry/data/data@" + name), std::string::npos) << e;
  }
}

TEST_F(NexusImport, RefusesMalformedValues) {
  NexusFile wrong_angles;
  wrong_angles.angles_rad = {0.0f, 1.0f};
  EXPECT_NE(error_of(wrong_angles).find("config/angles must be a vector of 4 angles"), std::string::npos);
  NexusFile three_d;
  three_d.strings["dimension"] = "3D";
  EXPECT_NE(error_of(three_d).find("only 2D"), std::string::npos);
  NexusFile order;
  order.strings["dim1"] = "horizontal";
  order.strings["dim2"] = "angle";
  EXPECT_NE(error_of(order).find("expected (channel, angle, horizontal)"), std::string::npos);
  NexusFile geometry;
  geometry.strings["geometry"] = "helical";
  EXPECT_NE(error_of(geometry).find("use one of: cone, parallel"), std::string::npos);
  NexusFile pixel;
  pixel.pixel = -1.0f;
  EXPECT_NE(error_of(pixel).find("pixel_size_h must be > 0"), std::string::npos);
  EXPECT_NE(error_of(NexusFile(), 3).find("frame 3 does not exist"), std::string::npos);
  NexusFile image;
  image.strings["data_type"] = "ImageData";
  EXPECT_NE(error_of(image).find("expected 'AcquisitionData'"), std::string::npos);
}

TEST_F(NexusImport, RefusesAFileThatIsNotHdf5) {
  const fs::path p = dir_ / "text.nxs";
  std::ofstream(p) << "not hdf5";
  try {
    read_nexus_acquisition(p);
    FAIL() << "no ImportError";
  } catch (const ImportError& e) {
    EXPECT_NE(std::string(e.what()).find("is not an HDF5"), std::string::npos) << e.what();
  }
}

TEST(NexusMaterials, BuiltInEqualsTheShippedFile) {
  const char* source = std::getenv("DXCT_SOURCE_DIR");
  ASSERT_NE(source, nullptr);
  const auto shipped = read_material_file(fs::path(source) / "configs/materials/gel_phantom.json");
  const auto builtin = gel_phantom_builtin_materials();
  ASSERT_EQ(shipped.materials.size(), builtin.materials.size());
  for (size_t k = 0; k < builtin.materials.size(); ++k) {
    EXPECT_EQ(shipped.materials[k].name, builtin.materials[k].name);
    EXPECT_DOUBLE_EQ(shipped.materials[k].mu_per_mm, builtin.materials[k].mu_per_mm);
  }
}

TEST(NexusSegmentation, ThresholdsAtMidpoints) {
  const std::vector<recon::Material> m{{"a", 0.0}, {"b", 1.0}, {"c", 3.0}};
  EXPECT_EQ(segment_at_midpoints({-1.0f, 0.4f, 0.6f, 1.9f, 2.1f, 9.0f}, m),
            (std::vector<uint8_t>{0, 0, 1, 1, 2, 2}));
}

}  // namespace
}  // namespace dxct::storage
