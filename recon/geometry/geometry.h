// Scan geometry: immutable, validated values (no libtorch here).
//
// Conventions (the scan-folder contract, docs/scan_format.md):
//  * Volume centred on the origin. Voxel (slice k, row i, col j) centre =
//    ((j - (nx-1)/2) vx, ((ny-1)/2 - i) vy, (k - (nz-1)/2) vz): x along
//    columns, y up (row 0 at the top), z along slices. 2D volumes have nz = 1.
//  * Every projection is a vector row as in ASTRA's *_vec geometries, kept
//    here in 3D form: ray-or-source (3), detector centre (3), u (3), v (3).
//    2D geometries live in the z = 0 plane with v = (0, 0, 1) and rows = 1.
//  * Detector pixel (row i, col j) centre =
//    det + (j - (cols-1)/2) u + (i - (rows-1)/2) v.
//  * Parallel rays are whole lines through the pixel centre along `ray`;
//    fan and cone rays start at the source and pass through the pixel centre.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace dxct::recon {

enum class GeometryType { parallel2d, fan2d, parallel3d, cone3d };

// "parallel2d" -> GeometryType; throws std::invalid_argument naming the
// allowed values.
GeometryType parse_geometry_type(const std::string& name);
std::string to_string(GeometryType type);
bool is_2d(GeometryType type);
bool is_parallel(GeometryType type);

struct VolumeGeometry {
  int64_t nz = 1, ny = 0, nx = 0;
  double vz_mm = 1.0, vy_mm = 1.0, vx_mm = 1.0;

  int64_t voxel_count() const { return nz * ny * nx; }
  bool is_2d() const { return nz == 1; }
  // Throws std::invalid_argument when a size or voxel size is not positive.
  void validate() const;
};

// One projection: 12 numbers, [ray_or_src(3), det(3), u(3), v(3)].
using ProjectionVector = std::array<double, 12>;

constexpr int kMaxSubrays = 16;

struct ProjectionGeometry {
  GeometryType type = GeometryType::parallel2d;
  int64_t rows = 1, cols = 0;
  std::vector<ProjectionVector> vectors;
  // Rays per detector pixel along each of its sides (2D: along u only): a
  // pixel's value is the mean of the line integrals through the centres of
  // its subrays x subrays (2D: subrays) equal parts, so a pixel wider than
  // the voxels (a binned detector) averages what its width covers, as the
  // measurement did. 1: the pixel centre's ray alone. At most kMaxSubrays.
  int subrays = 1;

  int64_t projection_count() const {
    return static_cast<int64_t>(vectors.size());
  }
  int64_t ray_count() const { return projection_count() * rows * cols; }
  // Throws std::invalid_argument on empty vectors, non-positive detector
  // size, zero-length u/v/ray vectors or non-finite numbers.
  void validate() const;
  // A geometry with only the listed projections (in the given order).
  ProjectionGeometry subset(const std::vector<int64_t>& indices) const;
};

// Circular parameters, expanded to vectors as ASTRA's geom_2vec does:
//   parallel2d: ray = (sin a, -cos a, 0), det = 0, u = (cos a, sin a, 0) du
//   fan2d:      src = (sin a, -cos a, 0) SO, det = (-sin a, cos a, 0) OD,
//               u = (cos a, sin a, 0) du
//   parallel3d: as parallel2d, v = (0, 0, dv)
//   cone3d:     as fan2d, v = (0, 0, dv)
struct CircularGeometry {
  GeometryType type = GeometryType::parallel2d;
  std::vector<double> angles_rad;
  int64_t rows = 1, cols = 0;
  double spacing_u_mm = 1.0;  // along a detector row (between columns)
  double spacing_v_mm = 1.0;  // between rows (3D only)
  double source_origin_mm = 0.0;    // fan2d / cone3d
  double origin_detector_mm = 0.0;  // fan2d / cone3d
};
ProjectionGeometry expand(const CircularGeometry& circular);

// 2D vector rows [ray_x, ray_y, det_x, det_y, u_x, u_y] (parallel2d) or
// [src_x, src_y, det_x, det_y, u_x, u_y] (fan2d) into the 3D form.
ProjectionVector from_2d_vector(const std::array<double, 6>& row);

// The largest gap (radians, in [0, pi]) between the projections' central-ray
// directions in the x-y plane, taken modulo pi (a view and the opposite one
// see the same lines): small for views around the full circle, about
// pi - arc for a limited arc. Parallel beams use the ray, fan and cone beams
// the source -> detector-centre direction.
double largest_view_gap_rad(const ProjectionGeometry& geometry);

}  // namespace dxct::recon
