#include "recon/geometry/geometry.h"

#include <cmath>

#include <string>

#include <gtest/gtest.h>

#include "recon/geometry/materials.h"

namespace dxct::recon {
namespace {

TEST(Geometry, ParseTypeNamesAllowedValues) {
  EXPECT_EQ(parse_geometry_type("cone3d"), GeometryType::cone3d);
  try {
    parse_geometry_type("helical");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("parallel2d, fan2d"), std::string::npos);
  }
}

TEST(Geometry, ExpandFanMatchesAstraVectors) {
  CircularGeometry c;
  c.type = GeometryType::fan2d;
  c.cols = 10;
  c.spacing_u_mm = 0.5;
  c.source_origin_mm = 100;
  c.origin_detector_mm = 50;
  c.angles_rad = {0.0, M_PI / 2};
  const auto g = expand(c);
  ASSERT_EQ(g.projection_count(), 2);
  // angle 0: source below the origin at (0, -100), detector above at (0, 50).
  const auto& v0 = g.vectors[0];
  EXPECT_NEAR(v0[0], 0.0, 1e-12);
  EXPECT_NEAR(v0[1], -100.0, 1e-12);
  EXPECT_NEAR(v0[4], 50.0, 1e-12);
  EXPECT_NEAR(v0[6], 0.5, 1e-12);
  // angle pi/2: source at (100, 0), u = (0, 0.5).
  const auto& v1 = g.vectors[1];
  EXPECT_NEAR(v1[0], 100.0, 1e-12);
  EXPECT_NEAR(v1[3], -50.0, 1e-12);
  EXPECT_NEAR(v1[7], 0.5, 1e-12);
  EXPECT_EQ(v1[11], 1.0);
}

TEST(Geometry, ExpandParallel3dHasVerticalRows) {
  CircularGeometry c;
  c.type = GeometryType::parallel3d;
  c.cols = 4;
  c.rows = 3;
  c.spacing_v_mm = 2.0;
  c.angles_rad = {0.25};
  const auto g = expand(c);
  EXPECT_NEAR(g.vectors[0][0], std::sin(0.25), 1e-15);
  EXPECT_NEAR(g.vectors[0][1], -std::cos(0.25), 1e-15);
  EXPECT_EQ(g.vectors[0][11], 2.0);
  EXPECT_EQ(g.rows, 3);
  EXPECT_NO_THROW(g.validate());
}

TEST(Geometry, ValidationNamesTheProblem) {
  ProjectionGeometry g;
  g.type = GeometryType::parallel2d;
  g.cols = 4;
  EXPECT_THROW(g.validate(), std::invalid_argument);
  g.vectors.push_back(from_2d_vector({0, 0, 0, 0, 1, 0}));
  EXPECT_THROW(g.validate(), std::invalid_argument);  // zero ray
  g.vectors[0] = from_2d_vector({0, 1, 0, 0, 1, 0});
  EXPECT_NO_THROW(g.validate());
  g.vectors[0][3] = NAN;
  EXPECT_THROW(g.validate(), std::invalid_argument);
  // A ray along the detector's row sees a whole line of voxels on one pixel.
  g.vectors[0] = from_2d_vector({1, 0, 0, 0, 1, 0});
  try {
    g.validate();
    FAIL() << "a ray parallel to u was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("runs along the detector"), std::string::npos) << e.what();
  }
  ProjectionGeometry cone;
  cone.type = GeometryType::cone3d;
  cone.cols = cone.rows = 2;
  // Source at -x, detector centre at +x, u along x: the ray lies in the u/v plane.
  cone.vectors.push_back({-10, 0, 0, 10, 0, 0, 1, 0, 0, 0, 0, 1});
  EXPECT_THROW(cone.validate(), std::invalid_argument);
  cone.vectors[0] = {-10, 0, 0, 10, 0, 0, 0, 1, 0, 0, 0, 1};
  EXPECT_NO_THROW(cone.validate());
  CircularGeometry c;
  c.type = GeometryType::cone3d;
  c.cols = 3;
  c.angles_rad = {0};
  EXPECT_THROW(expand(c), std::invalid_argument);  // no source distance
}

TEST(Geometry, VolumeAndMaterialValidation) {
  VolumeGeometry v;
  v.ny = 4;
  v.nx = 0;
  EXPECT_THROW(v.validate(), std::invalid_argument);
  v.nx = 4;
  v.vx_mm = -1;
  EXPECT_THROW(v.validate(), std::invalid_argument);
  v.vx_mm = 1;
  EXPECT_NO_THROW(v.validate());
  EXPECT_THROW(validate_materials({{"air", 0.0}}), std::invalid_argument);
  EXPECT_THROW(validate_materials({{"a", 0.1}, {"b", 0.1}}), std::invalid_argument);
  // Equal in single precision, which the solvers compute in.
  EXPECT_THROW(validate_materials({{"a", 0.02}, {"b", 0.02000000001}}), std::invalid_argument);
  EXPECT_NO_THROW(validate_materials({{"a", 0.02}, {"b", 0.0202}}));
  EXPECT_NO_THROW(validate_materials({{"air", 0.0}, {"al", 0.05}}));
}

// Limited angle as the automatic categorical start sees it.
TEST(Geometry, LargestViewGapModulo180Degrees) {
  auto gap_deg = [](GeometryType type, double first_deg, double arc_deg, int views) {
    CircularGeometry c;
    c.type = type;
    c.cols = 8;
    c.source_origin_mm = 100;
    c.origin_detector_mm = 50;
    for (int k = 0; k < views; ++k) c.angles_rad.push_back((first_deg + arc_deg * k / views) * M_PI / 180);
    return largest_view_gap_rad(expand(c)) * 180 / M_PI;
  };
  EXPECT_NEAR(gap_deg(GeometryType::parallel2d, 0, 180, 45), 4.0, 1e-9);   // uniform over 180
  EXPECT_NEAR(gap_deg(GeometryType::parallel2d, 0, 360, 20), 18.0, 1e-9);  // 360: opposite views pair up
  EXPECT_NEAR(gap_deg(GeometryType::parallel2d, 0, 90, 45), 92.0, 1e-9);   // 90 arc: 180 - 88
  EXPECT_NEAR(gap_deg(GeometryType::fan2d, 30, 120, 40), 63.0, 1e-9);      // fan, 120 arc from 30
  EXPECT_NEAR(gap_deg(GeometryType::cone3d, 0, 360, 12), 30.0, 1e-9);
  ProjectionGeometry one = expand([] {
    CircularGeometry c;
    c.cols = 8;
    c.angles_rad = {0.3};
    return c;
  }());
  EXPECT_NEAR(largest_view_gap_rad(one), M_PI, 1e-12);
}

TEST(Geometry, SubsetKeepsOrder) {
  CircularGeometry c;
  c.type = GeometryType::parallel2d;
  c.cols = 2;
  c.angles_rad = {0.0, 1.0, 2.0};
  const auto g = expand(c).subset({2, 0});
  ASSERT_EQ(g.projection_count(), 2);
  EXPECT_NEAR(g.vectors[0][0], std::sin(2.0), 1e-15);
  EXPECT_THROW(expand(c).subset({3}), std::out_of_range);
}

}  // namespace
}  // namespace dxct::recon
