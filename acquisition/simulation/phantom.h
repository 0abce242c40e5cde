// Benchmark phantoms: label images of multi-material patterns like sections
// of turbines, heat exchangers and honeycombs, and 3D volumes made by
// rotating a 2D pattern about z. Labels are material indices 0..m-1 with 0
// the background (air).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace dxct::acquisition {

enum class PatternKind { rings, spokes, holes, lattice, turbine, mixed };

// "rings" -> PatternKind; throws std::invalid_argument listing allowed names.
PatternKind parse_pattern_kind(const std::string& name);
std::vector<std::string> pattern_kind_names();

// The geometry lives in normalized coordinates [-1, 1] (object disc of radius
// 0.9) and depends on kind, materials and seed only; its thinnest features
// are 0.05 wide: 3.2 pixels at size 128, 1.6 at 64. The returned image or
// volume has size * supersample pixels per side.
struct PhantomOptions {
  PatternKind kind = PatternKind::mixed;
  int64_t size = 256;      // ny = nx = size (and nz = size in 3D)
  int materials = 6;       // labels 0..materials-1, all present
  uint64_t seed = 0;       // the same seed gives the same phantom
  int supersample = 1;     // render at size*supersample (for "twice as fine")
  // In [1, kMaxFeatureScale]: every thickness of the design (multiples of
  // the minimum feature width) grows by this factor, for small grids (e.g. 48^3).
  double feature_scale = 1.0;
};
// The generator's limits: make_phantom_2d / make_phantom_3d throw outside them.
constexpr int kMinPhantomMaterials = 2;
constexpr int kMaxPhantomMaterials = 16;
constexpr int64_t kMinPhantomSize = 16;
constexpr double kMaxFeatureScale = 4.0;

// [size][size] labels, row-major, row 0 at the top (y up).
std::vector<uint8_t> make_phantom_2d(const PhantomOptions& options);

// [size][size][size] labels: the 2D pattern of the same options rotated
// about the z axis (the pattern's horizontal axis is the radius, its vertical
// axis is z), inside a cylinder.
std::vector<uint8_t> make_phantom_3d(const PhantomOptions& options);

}  // namespace dxct::acquisition
