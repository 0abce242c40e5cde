#include "recon/geometry/geometry.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "recon/geometry/material_labels.h"
#include "recon/geometry/materials.h"

namespace dxct::recon {

namespace {

bool finite_vector(const ProjectionVector& v) {
  for (double x : v) {
    if (!std::isfinite(x)) return false;
  }
  return true;
}

double norm3(const ProjectionVector& v, int offset) {
  return std::sqrt(v[offset] * v[offset] + v[offset + 1] * v[offset + 1] +
                   v[offset + 2] * v[offset + 2]);
}

}  // namespace

GeometryType parse_geometry_type(const std::string& name) {
  if (name == "parallel2d") return GeometryType::parallel2d;
  if (name == "fan2d") return GeometryType::fan2d;
  if (name == "parallel3d") return GeometryType::parallel3d;
  if (name == "cone3d") return GeometryType::cone3d;
  throw std::invalid_argument("unknown geometry type '" + name +
                              "'; use one of: parallel2d, fan2d, parallel3d, "
                              "cone3d");
}

std::string to_string(GeometryType type) {
  switch (type) {
    case GeometryType::parallel2d: return "parallel2d";
    case GeometryType::fan2d: return "fan2d";
    case GeometryType::parallel3d: return "parallel3d";
    case GeometryType::cone3d: return "cone3d";
  }
  return "unknown";
}

bool is_2d(GeometryType type) {
  return type == GeometryType::parallel2d || type == GeometryType::fan2d;
}

bool is_parallel(GeometryType type) {
  return type == GeometryType::parallel2d || type == GeometryType::parallel3d;
}

void VolumeGeometry::validate() const {
  if (nz < 1 || ny < 1 || nx < 1) {
    std::ostringstream msg;
    msg << "volume shape [" << nz << ", " << ny << ", " << nx
        << "] has a non-positive size; give volume.shape as [ny, nx] or "
           "[nz, ny, nx] with positive sizes";
    throw std::invalid_argument(msg.str());
  }
  if (!(vz_mm > 0) || !(vy_mm > 0) || !(vx_mm > 0) || !std::isfinite(vz_mm) ||
      !std::isfinite(vy_mm) || !std::isfinite(vx_mm)) {
    std::ostringstream msg;
    msg << "voxel size (" << vz_mm << ", " << vy_mm << ", " << vx_mm
        << ") mm is not positive; set volume.voxel_mm to a positive number";
    throw std::invalid_argument(msg.str());
  }
}

void ProjectionGeometry::validate() const {
  if (vectors.empty()) {
    throw std::invalid_argument(
        "geometry has no projections; give geometry.angles_rad or "
        "geometry.vectors with one entry per projection");
  }
  if (cols < 1 || rows < 1) {
    std::ostringstream msg;
    msg << "detector size " << rows << " x " << cols
        << " is not positive; set geometry.detector.cols (and rows in 3D)";
    throw std::invalid_argument(msg.str());
  }
  if (is_2d(type) && rows != 1) {
    throw std::invalid_argument("a 2D geometry has one detector row; drop "
                                "geometry.detector.rows or use a 3D type");
  }
  if (subrays < 1 || subrays > kMaxSubrays) {
    throw std::invalid_argument("subrays " + std::to_string(subrays) + " must be in [1, " +
                                std::to_string(kMaxSubrays) + "] (rays per pixel side)");
  }
  for (size_t p = 0; p < vectors.size(); ++p) {
    const auto& v = vectors[p];
    if (!finite_vector(v)) {
      throw std::invalid_argument("geometry vector of projection " +
                                  std::to_string(p) +
                                  " has a non-finite entry");
    }
    if (norm3(v, 0) <= 0 && is_parallel(type)) {
      throw std::invalid_argument("ray direction of projection " +
                                  std::to_string(p) + " is zero");
    }
    if (norm3(v, 6) <= 0 || (!is_2d(type) && norm3(v, 9) <= 0)) {
      throw std::invalid_argument("detector u/v vector of projection " +
                                  std::to_string(p) + " is zero");
    }
    if (!is_parallel(type)) {
      double dx = v[3] - v[0], dy = v[4] - v[1], dz = v[5] - v[2];
      if (dx * dx + dy * dy + dz * dz <= 0) {
        throw std::invalid_argument("source and detector centre coincide in "
                                    "projection " + std::to_string(p));
      }
    }
    // The (central) ray must cross the detector: a ray along the detector's
    // plane, or u parallel to v, sees every voxel of a line on one pixel.
    const double r[3] = {is_parallel(type) ? v[0] : v[3] - v[0], is_parallel(type) ? v[1] : v[4] - v[1],
                         is_parallel(type) ? v[2] : v[5] - v[2]};
    const double r_norm = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
    double crossing = 0.0, scale = 0.0;
    if (is_2d(type)) {
      crossing = std::abs(r[0] * v[7] - r[1] * v[6]);
      scale = r_norm * norm3(v, 6);
    } else {
      const double n[3] = {v[7] * v[11] - v[8] * v[10], v[8] * v[9] - v[6] * v[11], v[6] * v[10] - v[7] * v[9]};
      crossing = std::abs(r[0] * n[0] + r[1] * n[1] + r[2] * n[2]);
      scale = r_norm * norm3(v, 6) * norm3(v, 9);
    }
    if (!(crossing > 1e-6 * scale)) {
      throw std::invalid_argument("the ray of projection " + std::to_string(p) +
                                  " runs along the detector (parallel to its u" +
                                  std::string(is_2d(type) ? "" : "/v plane, or u parallel to v") +
                                  "); check the order of the geometry vector's entries "
                                  "(ray or source, detector centre, u, v)");
    }
  }
}

ProjectionGeometry ProjectionGeometry::subset(
    const std::vector<int64_t>& indices) const {
  ProjectionGeometry out = *this;
  out.vectors.clear();
  for (int64_t i : indices) {
    if (i < 0 || i >= projection_count()) {
      throw std::out_of_range("projection index " + std::to_string(i) +
                              " out of range");
    }
    out.vectors.push_back(vectors[static_cast<size_t>(i)]);
  }
  return out;
}

ProjectionVector from_2d_vector(const std::array<double, 6>& r) {
  return {r[0], r[1], 0.0, r[2], r[3], 0.0, r[4], r[5], 0.0, 0.0, 0.0, 1.0};
}

ProjectionGeometry expand(const CircularGeometry& c) {
  ProjectionGeometry g;
  g.type = c.type;
  g.cols = c.cols;
  g.rows = is_2d(c.type) ? 1 : c.rows;
  const bool parallel = is_parallel(c.type);
  if (!parallel && !(c.source_origin_mm > 0)) {
    throw std::invalid_argument(
        "fan and cone geometries need geometry.source_origin_mm > 0");
  }
  if (!parallel && !(c.source_origin_mm + c.origin_detector_mm > 0)) {
    throw std::invalid_argument(
        "geometry.origin_detector_mm must keep the detector away from the "
        "source (source_origin_mm + origin_detector_mm > 0)");
  }
  const double dv = is_2d(c.type) ? 1.0 : c.spacing_v_mm;
  for (double a : c.angles_rad) {
    const double s = std::sin(a), co = std::cos(a);
    ProjectionVector v{};
    if (parallel) {
      v = {s, -co, 0, 0, 0, 0, co * c.spacing_u_mm, s * c.spacing_u_mm, 0,
           0, 0, dv};
    } else {
      v = {s * c.source_origin_mm, -co * c.source_origin_mm, 0,
           -s * c.origin_detector_mm, co * c.origin_detector_mm, 0,
           co * c.spacing_u_mm, s * c.spacing_u_mm, 0, 0, 0, dv};
    }
    g.vectors.push_back(v);
  }
  return g;
}

template <class T>
void labels_at_midpoints(const T* values, size_t n, const std::vector<double>& mu, uint8_t* labels) {
  std::vector<size_t> order(mu.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return mu[a] < mu[b]; });
  std::vector<double> cuts;
  for (size_t k = 1; k < order.size(); ++k) cuts.push_back(0.5 * (mu[order[k - 1]] + mu[order[k]]));
  for (size_t i = 0; i < n; ++i) {
    const double v = static_cast<double>(values[i]);
    labels[i] = static_cast<uint8_t>(order[std::upper_bound(cuts.begin(), cuts.end(), v) - cuts.begin()]);
  }
}
template void labels_at_midpoints<float>(const float*, size_t, const std::vector<double>&, uint8_t*);
template void labels_at_midpoints<double>(const double*, size_t, const std::vector<double>&, uint8_t*);

void validate_materials(const std::vector<Material>& materials) {
  if (materials.size() < 2) {
    throw std::invalid_argument(
        "a scene needs at least two materials (for example air and one "
        "solid); list them in materials as {name, mu_per_mm}");
  }
  if (materials.size() > 255) {
    throw std::invalid_argument("at most 255 materials fit a uint8 label");
  }
  for (size_t a = 0; a < materials.size(); ++a) {
    if (!(std::abs(materials[a].mu_per_mm) <= std::numeric_limits<float>::max())) {
      throw std::invalid_argument("material '" + materials[a].name +
                                  "' has a mu_per_mm that is not a finite single-precision number");
    }
    for (size_t b = 0; b < a; ++b) {
      // The solvers compute in single precision.
      if (static_cast<float>(materials[a].mu_per_mm) == static_cast<float>(materials[b].mu_per_mm)) {
        throw std::invalid_argument(
            "materials '" + materials[b].name + "' and '" + materials[a].name +
            "' share mu_per_mm " + std::to_string(materials[a].mu_per_mm) +
            " (in single precision, which the solvers compute in); every material needs a distinct "
            "coefficient");
      }
    }
  }
}

double largest_view_gap_rad(const ProjectionGeometry& geometry) {
  const bool parallel = geometry.type == GeometryType::parallel2d || geometry.type == GeometryType::parallel3d;
  std::vector<double> angles;
  for (const ProjectionVector& p : geometry.vectors) {
    const double dx = parallel ? p[0] : p[3] - p[0], dy = parallel ? p[1] : p[4] - p[1];
    if (dx == 0.0 && dy == 0.0) continue;
    double a = std::fmod(std::atan2(dy, dx), M_PI);
    if (a < 0) a += M_PI;
    angles.push_back(a);
  }
  if (angles.empty()) return M_PI;
  std::sort(angles.begin(), angles.end());
  double gap = angles.front() + M_PI - angles.back();
  for (size_t k = 1; k < angles.size(); ++k) gap = std::max(gap, angles[k] - angles[k - 1]);
  return gap;
}

}  // namespace dxct::recon
