#include "acquisition/simulation/phantom.h"

// How a phantom is made:
//  1. A pattern builder (one per PatternKind) lays out shapes in normalized
//     coordinates [-1, 1]^2 (x right, y up) inside the object disc of radius
//     0.9, painter's style: a later shape covers an earlier one. Each shape
//     paints an abstract "slot" (0 = air); thicknesses are multiples of the
//     minimum feature width f = kFeatureWidth (3.2 pixels at size 128).
//  2. The slots are measured on a fixed raster, both as 2D area and as the
//     volume of the body of revolution that make_phantom_3d builds, and are
//     given labels 1..m-1 largest first, each to the least filled label that
//     no touching slot already has (fluid slots first become air if the
//     pattern holds too little). While some label would get less than
//     kTargetArea / kTargetVolume, a large slot is cut in two (at its median
//     radius, or along a horizontal line when that would leave thin rings)
//     and the labels are dealt again.
//  3. The labelled pattern is point-sampled at pixel (or voxel) centres.
// All random draws come from one std::mt19937_64 seeded from the options, with
// the uniform variates made here (the standard distributions are
// implementation-defined), so a seed gives the same phantom on every run and,
// up to libm rounding at a boundary pixel, on every platform.

#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <random>
#include <sstream>
#include <stdexcept>
#include <utility>

namespace dxct::acquisition {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;
constexpr double kObjectRadius = 0.9;
constexpr int64_t kMaxSide2d = 8192;
constexpr int64_t kMaxSide3d = 1024;
constexpr int kBalanceRaster = 256;
// Minimum feature width in normalized units (the image spans 2): 3.2 pixels
// at size 128, 2 at 80, 1.6 at 64. The geometry does not depend on the size,
// so a seed gives the same object at every size and supersampling.
constexpr double kFeatureWidth = 0.05;
// Least share of the object each solid label should get, by 2D area and by
// volume of the body of revolution (smaller: central parts hold little).
constexpr double kTargetArea = 0.03;
constexpr double kTargetVolume = 0.02;
// Least air inside the object; fluid slots are emptied to reach it.
constexpr double kTargetAirArea = 0.04;
constexpr double kTargetAirVolume = 0.03;
constexpr int kMaxSplits = 64;

// ---------------------------------------------------------------- random

uint64_t mix64(uint64_t z) {
  z += 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

double unit_from_bits(uint64_t bits) {
  return static_cast<double>(bits >> 11) * 0x1.0p-53;
}

// A uniform [0, 1) value for lattice cell (a, b), fixed by the salt.
double cell_hash(uint64_t salt, int64_t a, int64_t b) {
  const uint64_t key = static_cast<uint64_t>(a) * 0xD1B54A32D192ED03ULL +
                       static_cast<uint64_t>(b);
  return unit_from_bits(mix64(salt ^ mix64(key)));
}

class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}
  uint64_t bits() { return engine_(); }
  double uniform(double lo, double hi) {
    return lo + (hi - lo) * unit_from_bits(engine_());
  }
  // Inclusive range.
  int integer(int lo, int hi) {
    if (hi <= lo) return lo;
    const auto span = static_cast<uint64_t>(hi - lo) + 1;
    return lo + static_cast<int>(engine_() % span);
  }
  bool chance(double p) { return uniform(0.0, 1.0) < p; }

 private:
  std::mt19937_64 engine_;
};

// ---------------------------------------------------------------- shapes

struct Point {
  double x, y, r, theta;
};

Point make_point(double x, double y) {
  return {x, y, std::sqrt(x * x + y * y), std::atan2(y, x)};
}

// A shape returns the slot it paints at a point, or -1 where it is absent.
using Shape = std::function<int(const Point&)>;
// Slot of a hole or cell interior from its centre radius and a uniform value
// fixed per cell; -1 leaves the interior to the shapes below.
using Fill = std::function<int(double centre_r, double u)>;

Fill constant_fill(int slot) {
  return [slot](double, double) { return slot; };
}

// slot_if_below when u < p, else slot_else.
Fill chance_fill(double p, int slot_if_below, int slot_else) {
  return [=](double, double u) { return u < p ? slot_if_below : slot_else; };
}

Shape annulus(double r0, double r1, int slot) {
  return [=](const Point& p) { return (p.r >= r0 && p.r < r1) ? slot : -1; };
}

Shape disc_at(double cx, double cy, double radius, int slot) {
  return [=](const Point& p) {
    const double dx = p.x - cx, dy = p.y - cy;
    return dx * dx + dy * dy <= radius * radius ? slot : -1;
  };
}

// `count` bars (spokes, blades) from r0 to r1 about the centre, tapering from
// half width hw0 to hw1 (true thickness, measured across the bar). The bar
// centre line is at angle phase + twist (r - r0), so twist curves the bars.
struct BarsParams {
  int count = 6;
  double r0 = 0.0, r1 = 1.0, phase = 0.0, twist = 0.0;
  double hw0 = 0.05, hw1 = 0.05;
  std::vector<int> slots;  // bar k gets slots[k % size]
};

Shape bars(const BarsParams& b) {
  return [b](const Point& p) -> int {
    if (p.r < b.r0 || p.r > b.r1) return -1;
    const double step = kTwoPi / b.count;
    const double t = p.theta - b.phase - b.twist * (p.r - b.r0);
    const double index = std::round(t / step);
    const double delta = t - index * step;
    const double s = (p.r - b.r0) / (b.r1 - b.r0);
    const double hw = b.hw0 + (b.hw1 - b.hw0) * s;
    const double slope = p.r * b.twist;
    const double cos_lean = 1.0 / std::sqrt(1.0 + slope * slope);
    if (p.r * std::abs(std::sin(delta)) * cos_lean > hw) return -1;
    int64_t k = static_cast<int64_t>(index) % b.count;
    if (k < 0) k += b.count;
    return b.slots[static_cast<size_t>(k) % b.slots.size()];
  };
}

// A disc that lattice cells must stay clear of (pins set over a lattice).
struct KeepOut {
  double x, y, radius;
};

bool clear_of(const std::vector<KeepOut>& keep_out, double x, double y,
              double radius) {
  for (const KeepOut& k : keep_out) {
    const double dx = x - k.x, dy = y - k.y, reach = radius + k.radius;
    if (dx * dx + dy * dy < reach * reach) return false;
  }
  return true;
}

// `count` round holes on a circle; with bore_radius > 0 each is a tube: a
// wall of wall_slot around a bore filled by `fill`.
struct PolarHolesParams {
  int count = 8;
  double ring_radius = 0.5, phase = 0.0, hole_radius = 0.05;
  double bore_radius = 0.0;
  int wall_slot = -1;
  std::vector<KeepOut> keep_out;  // holes overlapping these are left out
  uint64_t salt = 0;
  Fill fill;
};

Shape polar_holes(const PolarHolesParams& h) {
  return [h](const Point& p) -> int {
    if (std::abs(p.r - h.ring_radius) > h.hole_radius) return -1;
    const double step = kTwoPi / h.count;
    const double t = p.theta - h.phase;
    const double index = std::round(t / step);
    const double delta = t - index * step;
    const double d2 = p.r * p.r + h.ring_radius * h.ring_radius -
                      2.0 * p.r * h.ring_radius * std::cos(delta);
    if (d2 > h.hole_radius * h.hole_radius) return -1;
    if (!h.keep_out.empty()) {
      const double a = h.phase + index * step;
      if (!clear_of(h.keep_out, h.ring_radius * std::cos(a),
                    h.ring_radius * std::sin(a), h.hole_radius)) {
        return -1;
      }
    }
    if (h.bore_radius > 0.0 && d2 >= h.bore_radius * h.bore_radius) {
      return h.wall_slot;
    }
    int64_t k = static_cast<int64_t>(index) % h.count;
    if (k < 0) k += h.count;
    return h.fill(h.ring_radius, cell_hash(h.salt, k, 0));
  };
}

// Nearest point of a triangular (hex) or square lattice with the given
// spacing, in lattice indices (ci, cj) and coordinates (cx, cy).
void nearest_lattice_point(bool hex, double spacing, double x, double y,
                           int64_t& ci, int64_t& cj, double& cx, double& cy) {
  if (!hex) {
    ci = static_cast<int64_t>(std::round(x / spacing));
    cj = static_cast<int64_t>(std::round(y / spacing));
    cx = static_cast<double>(ci) * spacing;
    cy = static_cast<double>(cj) * spacing;
    return;
  }
  // Basis e1 = (s, 0), e2 = (s/2, s sqrt(3)/2): the nearest point is a corner
  // of the rhombus that holds (x, y).
  const double h = spacing * std::sqrt(3.0) / 2.0;
  const double b = y / h;
  const double a = x / spacing - b / 2.0;
  const double a0 = std::floor(a), b0 = std::floor(b);
  double best = 1e300;
  for (int da = 0; da < 2; ++da) {
    for (int db = 0; db < 2; ++db) {
      const double ia = a0 + da, ib = b0 + db;
      const double px = ia * spacing + ib * spacing / 2.0;
      const double py = ib * h;
      const double d = (px - x) * (px - x) + (py - y) * (py - y);
      if (d < best) {
        best = d;
        ci = static_cast<int64_t>(ia);
        cj = static_cast<int64_t>(ib);
        cx = px;
        cy = py;
      }
    }
  }
}

// A lattice of round holes (flow channels) in the band [band_min, band_max);
// only holes lying wholly inside [band_min + margin_in, band_max - margin_out]
// and clear of the keep-out discs are drawn.
struct HoleGridParams {
  bool hex = true;
  double pitch = 0.12, rotation = 0.0, hole_radius = 0.035;
  double bore_radius = 0.0;  // > 0: tubes with wall_slot walls
  int wall_slot = -1;
  double band_min = 0.0, band_max = 1.0, margin_in = 0.0, margin_out = 0.0;
  std::vector<KeepOut> keep_out;
  uint64_t salt = 0;
  Fill fill;
};

Shape hole_grid(const HoleGridParams& g) {
  const double c = std::cos(g.rotation), s = std::sin(g.rotation);
  return [g, c, s](const Point& p) -> int {
    if (p.r < g.band_min || p.r >= g.band_max) return -1;
    const double lx = c * p.x + s * p.y, ly = -s * p.x + c * p.y;
    int64_t ci = 0, cj = 0;
    double cx = 0.0, cy = 0.0;
    nearest_lattice_point(g.hex, g.pitch, lx, ly, ci, cj, cx, cy);
    const double cr = std::sqrt(cx * cx + cy * cy);
    if (cr - g.hole_radius < g.band_min + g.margin_in ||
        cr + g.hole_radius > g.band_max - g.margin_out) {
      return -1;
    }
    const double d2 = (lx - cx) * (lx - cx) + (ly - cy) * (ly - cy);
    if (d2 > g.hole_radius * g.hole_radius) return -1;
    if (!g.keep_out.empty() && !clear_of(g.keep_out, c * cx - s * cy,
                                         s * cx + c * cy, g.hole_radius)) {
      return -1;
    }
    if (g.bore_radius > 0.0 && d2 >= g.bore_radius * g.bore_radius) {
      return g.wall_slot;
    }
    return g.fill(cr, cell_hash(g.salt, ci, cj));
  };
}

// Hexagonal (honeycomb) or square cells of apothem `apothem` with walls of
// half thickness wall_half, in the band [band_min, band_max). Cell interiors
// are clipped to the band shrunk by the margins and a full wall thickness, and
// to the outside of the keep-out discs; cells centred outside that are solid.
struct CellGridParams {
  bool hex = true;
  double apothem = 0.09, wall_half = 0.025, rotation = 0.0;
  double band_min = 0.0, band_max = 1.0, margin_in = 0.0, margin_out = 0.0;
  std::vector<KeepOut> keep_out;
  int wall_slot_inner = 1, wall_slot_outer = 1;
  double wall_split_radius = 0.0;  // walls outside it use wall_slot_outer
  uint64_t salt = 0;
  Fill fill;
};

Shape cell_grid(const CellGridParams& g) {
  const double c = std::cos(g.rotation), s = std::sin(g.rotation);
  const double circumradius =
      g.hex ? g.apothem * 2.0 / std::sqrt(3.0) : g.apothem * std::sqrt(2.0);
  return [g, c, s, circumradius](const Point& p) -> int {
    if (p.r < g.band_min || p.r >= g.band_max) return -1;
    const double lx = c * p.x + s * p.y, ly = -s * p.x + c * p.y;
    int64_t ci = 0, cj = 0;
    double cx = 0.0, cy = 0.0;
    nearest_lattice_point(g.hex, 2.0 * g.apothem, lx, ly, ci, cj, cx, cy);
    const double dx = lx - cx, dy = ly - cy;
    double norm = 0.0;
    if (g.hex) {
      const double k = std::sqrt(3.0) / 2.0;
      norm = std::max({std::abs(dx), std::abs(0.5 * dx + k * dy),
                       std::abs(-0.5 * dx + k * dy)});
    } else {
      norm = std::max(std::abs(dx), std::abs(dy));
    }
    const int wall =
        p.r < g.wall_split_radius ? g.wall_slot_inner : g.wall_slot_outer;
    const double cr = std::sqrt(cx * cx + cy * cy);
    // A band starting at the centre has no inner edge to clip against.
    const double lo =
        g.band_min > 0.0 ? g.band_min + g.margin_in + 2.0 * g.wall_half : -1.0;
    const double hi = g.band_max - g.margin_out - 2.0 * g.wall_half;
    const bool open = cr >= lo && cr <= hi && p.r >= lo && p.r <= hi &&
                      norm < g.apothem - g.wall_half;
    if (!open) return wall;
    // Keep-out discs clip cells like the band edges do, and cells centred
    // close to one (which would leave a sliver) are solid.
    if (!g.keep_out.empty() && (!clear_of(g.keep_out, p.x, p.y, 0.0) ||
                                !clear_of(g.keep_out, c * cx - s * cy,
                                          s * cx + c * cy, 0.25 * g.apothem))) {
      return wall;
    }
    return g.fill(cr, cell_hash(g.salt, ci, cj));
  };
}

class Pattern {
 public:
  int new_slot() { return slot_count_++; }
  // A slot that may be left empty (air), e.g. the fluid of a channel, when
  // the pattern would otherwise hold too little air.
  int new_fluid_slot() {
    fluid_slots_.push_back(slot_count_);
    return slot_count_++;
  }
  int slot_count() const { return slot_count_; }
  const std::vector<int>& fluid_slots() const { return fluid_slots_; }
  void add(Shape shape) { shapes_.push_back(std::move(shape)); }

  // The slot of the topmost shape at p, 0 (air) where none is.
  int slot_at(const Point& p) const {
    for (auto it = shapes_.rbegin(); it != shapes_.rend(); ++it) {
      const int slot = (*it)(p);
      if (slot >= 0) return slot;
    }
    return 0;
  }

 private:
  int slot_count_ = 1;  // slot 0 is air
  std::vector<int> fluid_slots_;
  std::vector<Shape> shapes_;
};

// ---------------------------------------------------------------- builders
// f is the minimum feature width in normalized units. Zone radii are absolute
// (the object radius is 0.9); thicknesses are multiples of f.

// Concentric rings around a solid core, one or two of them air gaps.
void build_rings(Pattern& pat, Rng& rng, double f, int materials) {
  const double core_r = std::max(rng.uniform(0.09, 0.15), 2.0 * f);
  pat.add(annulus(0.0, core_r, pat.new_slot()));
  const double bore_max = core_r - 1.2 * f;
  if (rng.chance(0.5) && bore_max >= 0.6 * f) {
    pat.add(annulus(0.0, rng.uniform(0.6 * f, bore_max), 0));
  }
  const int count =
      rng.integer(std::max(7, materials + 1), std::max(10, materials + 1));
  std::vector<double> widths(static_cast<size_t>(count));
  for (double& w : widths) w = rng.uniform(1.0, 2.0);
  const double scale = (kObjectRadius - core_r) /
                       std::accumulate(widths.begin(), widths.end(), 0.0);
  // One air gap in the outer half (where the body of revolution has its
  // volume), maybe a second anywhere.
  std::vector<bool> air(static_cast<size_t>(count), false);
  const int air_count = rng.integer(1, 2);
  for (int placed = 0, tries = 0; placed < air_count && tries < 100; ++tries) {
    const int k = rng.integer(placed == 0 ? count / 2 : 1, count - 2);
    if (air[k] || air[k - 1] || air[k + 1]) continue;
    air[k] = true;
    ++placed;
  }
  double r = core_r;
  for (int k = 0; k < count; ++k) {
    const double next = k + 1 == count ? kObjectRadius : r + widths[k] * scale;
    pat.add(annulus(r, next, air[k] ? 0 : pat.new_slot()));
    r = next;
  }
}

// A wheel: hub with bore, sleeve and bolt circle, straight or slightly curved
// spokes (one or two alternating materials), rim and tyre.
void build_spokes(Pattern& pat, Rng& rng, double f, int) {
  const double hub_r = rng.uniform(0.24, 0.32);
  const double rim_r = rng.uniform(0.60, 0.68);
  const double tyre_r = rim_r + rng.uniform(1.6, 2.2) * f;
  const double tread_r = kObjectRadius - rng.uniform(1.0, 1.4) * f;
  pat.add(annulus(0.0, hub_r, pat.new_slot()));
  pat.add(annulus(rim_r, tyre_r, pat.new_slot()));
  pat.add(annulus(tyre_r, tread_r, pat.new_slot()));
  pat.add(annulus(tread_r, kObjectRadius, pat.new_slot()));

  const double bore_r = rng.uniform(0.9, 1.4) * f;
  const double sleeve_r = bore_r + rng.uniform(1.0, 1.4) * f;
  pat.add(annulus(0.0, sleeve_r, pat.new_slot()));
  pat.add(annulus(0.0, bore_r, rng.chance(0.4) ? pat.new_slot() : 0));

  const double room = (hub_r - sleeve_r) / 2.0;
  const double bolt_r = std::min(rng.uniform(0.6, 0.8) * f, room - 0.6 * f);
  if (bolt_r >= 0.5 * f) {
    PolarHolesParams h;
    h.ring_radius = sleeve_r + room;
    const int fit =
        static_cast<int>(kTwoPi * h.ring_radius / (2.0 * bolt_r + 1.2 * f));
    h.count = std::min(rng.integer(4, 8), std::max(3, fit));
    h.phase = rng.uniform(0.0, kTwoPi);
    h.hole_radius = bolt_r;
    h.fill = constant_fill(pat.new_slot());
    pat.add(polar_holes(h));
  }

  BarsParams b;
  b.r0 = hub_r;
  b.r1 = rim_r;
  b.phase = rng.uniform(0.0, kTwoPi);
  b.twist = rng.chance(0.5) ? rng.uniform(-0.9, 0.9) : 0.0;
  b.hw0 = rng.uniform(1.0, 1.4) * f;
  b.hw1 = std::max(0.6 * f, b.hw0 * rng.uniform(0.65, 0.9));
  const bool alternate = rng.chance(0.6);
  b.count = rng.integer(5, 10);
  if (alternate && b.count % 2 == 1) ++b.count;
  const double lean = std::sqrt(1.0 + (hub_r * b.twist) * (hub_r * b.twist));
  while (b.count > 3 &&
         kTwoPi * hub_r / b.count < 2.0 * b.hw0 * lean + 1.2 * f) {
    b.count -= alternate ? 2 : 1;
  }
  b.slots = {pat.new_slot()};
  if (alternate) b.slots.push_back(pat.new_slot());
  pat.add(bars(b));
}

// A heat exchanger: a body with dense flow channels (hex or square round
// holes, or square cells) in the core, a baffle ring, rings of tubes outside
// it, a shell-side gap and a casing. Some channels and tubes hold a fluid
// (another material).
void build_holes(Pattern& pat, Rng& rng, double f, int) {
  const double casing_r = kObjectRadius - rng.uniform(1.2, 1.8) * f;
  const double inner_r = rng.uniform(0.34, 0.48);
  const double shell_gap_r = casing_r - rng.uniform(0.9, 1.2) * f;
  const int casing = pat.new_slot();
  const int outer_body = pat.new_slot();
  const int inner_body = pat.new_slot();
  pat.add(annulus(0.0, shell_gap_r, outer_body));
  pat.add(annulus(shell_gap_r, casing_r, 0));
  pat.add(annulus(casing_r, kObjectRadius, casing));
  pat.add(annulus(0.0, inner_r, inner_body));
  double zone_r = inner_r;
  if (rng.chance(0.7)) {
    const double w = rng.uniform(1.0, 1.4) * f;
    pat.add(annulus(inner_r, inner_r + w, pat.new_slot()));
    zone_r += w;
  }
  const int fluid_a = pat.new_fluid_slot();
  const int fluid_b = pat.new_fluid_slot();
  const int tube_wall = pat.new_slot();

  const double fluid_share = rng.uniform(0.2, 0.35);
  if (rng.chance(0.6)) {
    HoleGridParams g;
    g.hex = rng.chance(0.7);
    const double d = rng.uniform(1.3, 1.7) * f;
    g.pitch = d + rng.uniform(1.0, 1.3) * f;
    g.hole_radius = d / 2.0;
    g.rotation = rng.uniform(0.0, kPi);
    g.band_min = 0.0;
    g.band_max = inner_r;
    g.margin_out = 0.8 * f;
    g.salt = rng.bits();
    g.fill = chance_fill(fluid_share, fluid_a, 0);
    pat.add(hole_grid(g));
  } else {
    CellGridParams c;
    c.hex = rng.chance(0.3);
    c.apothem = rng.uniform(1.1, 1.4) * f;
    c.wall_half = rng.uniform(0.5, 0.6) * f;
    c.rotation = rng.uniform(0.0, kPi);
    c.band_min = 0.0;
    c.band_max = inner_r;
    c.margin_out = 0.3 * f;
    c.wall_slot_inner = c.wall_slot_outer = inner_body;
    c.salt = rng.bits();
    c.fill = chance_fill(fluid_share, fluid_a, 0);
    pat.add(cell_grid(c));
  }

  const double outer = rng.uniform(1.6, 2.0) * f;
  const double bore = outer - rng.uniform(0.9, 1.1) * f;
  const double first = zone_r + 0.8 * f + outer;
  const double last = shell_gap_r - 0.8 * f - outer;
  const double ring_pitch = 2.0 * outer + rng.uniform(0.8, 1.2) * f;
  const double tube_fluid = rng.uniform(0.3, 0.5);
  for (double rho = first; rho <= last + 1e-9; rho += ring_pitch) {
    PolarHolesParams h;
    h.ring_radius = rho;
    h.count = std::max(
        3, static_cast<int>(kTwoPi * rho /
                            (2.0 * outer + rng.uniform(0.9, 1.5) * f)));
    h.phase = rng.uniform(0.0, kTwoPi);
    h.hole_radius = outer;
    h.bore_radius = bore;
    h.wall_slot = tube_wall;
    h.salt = rng.bits();
    h.fill = chance_fill(tube_fluid, fluid_b, 0);
    pat.add(polar_holes(h));
  }
}

// Curved turbine blades between a disc (bore, web, cooling holes, rim with
// blade roots) and a shroud, an air gap and a lined casing.
void build_turbine(Pattern& pat, Rng& rng, double f, int) {
  const double bore_r = rng.uniform(1.0, 1.6) * f;
  const double hub_r = rng.uniform(0.22, 0.30);
  const double root_r = hub_r + rng.uniform(0.08, 0.12);
  const double liner_r = kObjectRadius - rng.uniform(2.2, 2.8) * f;
  const double casing_r = liner_r + rng.uniform(1.0, 1.3) * f;
  const double shroud_out = liner_r - rng.uniform(1.0, 1.4) * f;
  const double tip_r = shroud_out - rng.uniform(1.0, 1.4) * f;

  const double web_r = rng.uniform(0.45, 0.6) * hub_r;
  pat.add(annulus(0.0, hub_r, pat.new_slot()));
  pat.add(annulus(0.0, std::max(web_r, bore_r + 1.2 * f), pat.new_slot()));
  pat.add(annulus(hub_r, root_r, pat.new_slot()));
  pat.add(annulus(0.0, bore_r, 0));
  pat.add(annulus(tip_r, shroud_out, pat.new_slot()));
  pat.add(annulus(liner_r, casing_r, pat.new_slot()));
  pat.add(annulus(casing_r, kObjectRadius, pat.new_slot()));

  const double hole_r =
      std::min(rng.uniform(0.55, 0.75) * f, (hub_r - bore_r) / 2.0 - 0.6 * f);
  if (hole_r >= 0.5 * f) {
    PolarHolesParams h;
    h.ring_radius = (bore_r + hub_r) / 2.0;
    const int fit =
        static_cast<int>(kTwoPi * h.ring_radius / (2.0 * hole_r + 1.2 * f));
    h.count = std::min(rng.integer(6, 12), std::max(3, fit));
    h.phase = rng.uniform(0.0, kTwoPi);
    h.hole_radius = hole_r;
    h.fill = constant_fill(0);
    pat.add(polar_holes(h));
  }

  BarsParams blade;
  blade.r0 = root_r;
  blade.r1 = tip_r;
  blade.phase = rng.uniform(0.0, kTwoPi);
  blade.twist = (rng.chance(0.5) ? 1.0 : -1.0) * rng.uniform(0.9, 1.6);
  blade.hw0 = rng.uniform(0.8, 1.0) * f;
  blade.hw1 = rng.uniform(0.5, 0.6) * f;
  // Blade roots: wider straight stubs sunk into the disc rim.
  BarsParams root;
  root.r0 = root_r - rng.uniform(0.5, 0.8) * (root_r - hub_r);
  root.r1 = root_r;
  root.phase = blade.phase;
  root.hw0 = root.hw1 = blade.hw0 + rng.uniform(0.15, 0.3) * f;
  blade.count = rng.integer(12, 22);
  const double lean =
      std::sqrt(1.0 + (root_r * blade.twist) * (root_r * blade.twist));
  while (blade.count > 8 &&
         (kTwoPi * root_r / blade.count < 2.0 * blade.hw0 * lean + 1.2 * f ||
          kTwoPi * root.r0 / blade.count < 2.0 * root.hw0 + 1.2 * f)) {
    --blade.count;
  }
  root.count = blade.count;
  blade.slots = {pat.new_slot()};
  if (kTwoPi * root.r0 / root.count - 2.0 * root.hw0 >= 1.0 * f) {
    root.slots = {pat.new_slot()};
    pat.add(bars(root));
  }
  pat.add(bars(blade));
}

// A honeycomb core (hexagonal cells, walls of two materials, some cells
// filled) between a central insert with a doubler ring and a face sheet.
void build_lattice(Pattern& pat, Rng& rng, double f, int) {
  const double skin_r = kObjectRadius - rng.uniform(1.0, 1.6) * f;
  const double insert_r = rng.uniform(0.20, 0.32);
  const double doubler_r = insert_r - rng.uniform(1.0, 1.3) * f;
  pat.add(annulus(skin_r, kObjectRadius, pat.new_slot()));
  pat.add(annulus(0.0, insert_r, pat.new_slot()));
  pat.add(annulus(doubler_r, insert_r, pat.new_slot()));
  const double bore_max = doubler_r - 1.5 * f;
  if (rng.chance(0.5) && bore_max >= 1.0 * f) {
    pat.add(annulus(0.0, rng.uniform(1.0 * f, bore_max), 0));
  }

  CellGridParams c;
  c.hex = true;
  c.apothem = rng.uniform(1.7, 2.1) * f;
  c.wall_half = rng.uniform(0.5, 0.55) * f;
  c.rotation = rng.uniform(0.0, kPi / 3.0);
  c.band_min = insert_r;
  c.band_max = skin_r;
  c.wall_slot_inner = pat.new_slot();
  c.wall_slot_outer = pat.new_slot();
  c.wall_split_radius = rng.uniform(0.50, 0.65);
  c.salt = rng.bits();
  const int filler_a = pat.new_slot();
  const int filler_b = pat.new_fluid_slot();
  const double band_lo = rng.uniform(insert_r + 0.1, 0.6);
  const double band_hi = band_lo + rng.uniform(0.12, 0.18);
  const double sparse = rng.uniform(0.1, 0.2);
  c.fill = [=](double centre_r, double u) {
    if (centre_r >= band_lo && centre_r < band_hi && u < 0.85) return filler_a;
    return u < sparse ? filler_b : 0;
  };
  pat.add(cell_grid(c));
}

// Several motifs in one part: a channel or honeycomb core, a ring, square or
// hex cells, a second ring, blades or tubes, a casing, and pins set across the
// first ring so that materials of non-neighbouring zones touch. Fluids and
// fillers recur in several zones.
void build_mixed(Pattern& pat, Rng& rng, double f, int) {
  const double casing_r = kObjectRadius - rng.uniform(1.0, 1.6) * f;
  const double ring1_r = rng.uniform(0.22, 0.27);
  const double ring1_w = rng.uniform(1.0, 1.3) * f;
  const double ring2_r = rng.uniform(0.52, 0.57);
  const double ring2_w = rng.uniform(1.0, 1.3) * f;
  const double edge = 0.5 * f;  // solid margin between holes and a ring
  // Blades need room between the second ring and a shroud under the casing.
  const bool blades =
      rng.chance(0.5) && casing_r - 1.4 * f - (ring2_r + ring2_w) >= 3.0 * f;

  const int core_body = pat.new_slot();
  const int fluid_a = pat.new_fluid_slot();
  const int fluid_b = pat.new_fluid_slot();
  const int pin_a = pat.new_slot();
  const int pin_b = pat.new_slot();
  pat.add(annulus(0.0, ring1_r, core_body));
  pat.add(annulus(ring1_r, ring1_r + ring1_w, pat.new_slot()));
  pat.add(annulus(ring2_r, ring2_r + ring2_w, pat.new_slot()));
  pat.add(annulus(casing_r, kObjectRadius, pat.new_slot()));

  // Pins across the first ring, alternating two materials; lattices keep
  // clear of them.
  std::vector<KeepOut> pins;
  std::vector<int> pin_slots;
  const auto place_pins = [&](double ring_r, double ring_w, int count) {
    const double rho = ring_r + ring_w / 2.0;
    const double radius = ring_w / 2.0 + rng.uniform(0.7, 0.9) * f;
    const double phase = rng.uniform(0.0, kTwoPi);
    for (int k = 0; k < count; ++k) {
      const double a = phase + kTwoPi * k / count;
      pins.push_back({rho * std::cos(a), rho * std::sin(a), radius});
      pin_slots.push_back(k % 2 == 0 ? pin_a : pin_b);
    }
  };
  place_pins(ring1_r, ring1_w, 2 * rng.integer(2, 4));
  std::vector<KeepOut> keep_out = pins;
  for (KeepOut& k : keep_out) k.radius += 0.8 * f;

  const double p_a = rng.uniform(0.15, 0.3), p_b = rng.uniform(0.15, 0.3);
  const Fill two_fluids = [=](double, double u) {
    return u < p_a ? fluid_a : (u < p_a + p_b ? fluid_b : 0);
  };
  if (rng.chance(0.5)) {
    HoleGridParams g;
    g.hex = true;
    const double d = rng.uniform(1.3, 1.7) * f;
    g.pitch = d + rng.uniform(1.0, 1.3) * f;
    g.hole_radius = d / 2.0;
    g.rotation = rng.uniform(0.0, kPi);
    g.band_min = 0.0;
    g.band_max = ring1_r;
    g.margin_out = edge;
    g.keep_out = keep_out;
    g.salt = rng.bits();
    g.fill = two_fluids;
    pat.add(hole_grid(g));
  } else {
    CellGridParams c;
    c.hex = true;
    c.apothem = rng.uniform(1.3, 1.6) * f;
    c.wall_half = rng.uniform(0.5, 0.6) * f;
    c.rotation = rng.uniform(0.0, kPi);
    c.band_min = 0.0;
    c.band_max = ring1_r;
    c.keep_out = keep_out;
    c.wall_slot_inner = c.wall_slot_outer = core_body;
    c.salt = rng.bits();
    c.fill = two_fluids;
    pat.add(cell_grid(c));
  }

  CellGridParams mid;
  mid.hex = rng.chance(0.5);
  mid.apothem = rng.uniform(1.4, 1.8) * f;
  mid.wall_half = rng.uniform(0.5, 0.6) * f;
  mid.rotation = rng.uniform(0.0, kPi);
  mid.band_min = ring1_r + ring1_w;
  mid.band_max = ring2_r;
  mid.keep_out = keep_out;
  mid.wall_slot_inner = mid.wall_slot_outer = pat.new_slot();
  mid.salt = rng.bits();
  const int filler = pat.new_slot();
  const double p_f = rng.uniform(0.2, 0.35), p_fa = rng.uniform(0.1, 0.2);
  mid.fill = [=](double, double u) {
    return u < p_f ? filler : (u < p_f + p_fa ? fluid_a : 0);
  };
  pat.add(cell_grid(mid));

  const double band_lo = ring2_r + ring2_w;
  if (blades) {
    // Blades from the second ring to a shroud, air between them.
    const double shroud_r = casing_r - rng.uniform(1.0, 1.4) * f;
    pat.add(annulus(shroud_r, casing_r, pat.new_slot()));
    BarsParams blade;
    blade.r0 = band_lo;
    blade.r1 = shroud_r;
    blade.phase = rng.uniform(0.0, kTwoPi);
    blade.twist = (rng.chance(0.5) ? 1.0 : -1.0) * rng.uniform(0.6, 1.2);
    blade.hw0 = rng.uniform(0.8, 1.0) * f;
    blade.hw1 = rng.uniform(0.55, 0.65) * f;
    blade.count = rng.integer(16, 26);
    const double lean =
        std::sqrt(1.0 + (band_lo * blade.twist) * (band_lo * blade.twist));
    while (blade.count > 6 &&
           kTwoPi * band_lo / blade.count < 2.0 * blade.hw0 * lean + 1.2 * f) {
      --blade.count;
    }
    // Every third blade is of the second pins' material.
    blade.slots = {pat.new_slot()};
    if (blade.count % 3 == 0) {
      blade.slots = {blade.slots[0], blade.slots[0], pin_b};
    }
    pat.add(bars(blade));
  } else {
    // Tubes, mostly empty, in a body.
    const int body = pat.new_slot();
    const int wall = pat.new_slot();
    pat.add(annulus(band_lo, casing_r, body));
    PolarHolesParams h;
    h.ring_radius = (band_lo + casing_r) / 2.0;
    h.hole_radius =
        std::min(rng.uniform(1.5, 1.9) * f, (casing_r - band_lo) / 2.0 - edge);
    h.bore_radius = h.hole_radius - rng.uniform(0.9, 1.1) * f;
    if (h.bore_radius >= 0.4 * f) {
      h.count = std::max(3, static_cast<int>(kTwoPi * h.ring_radius /
                                             (2.0 * h.hole_radius + 1.2 * f)));
      h.phase = rng.uniform(0.0, kTwoPi);
      h.wall_slot = wall;
      h.salt = rng.bits();
      h.fill = chance_fill(0.3, fluid_b, 0);
      pat.add(polar_holes(h));
    }
  }
  for (size_t k = 0; k < pins.size(); ++k) {
    pat.add(disc_at(pins[k].x, pins[k].y, pins[k].radius, pin_slots[k]));
  }
}

// ---------------------------------------------------------------- labels

// A pattern with its slots cut and mapped to material labels.
class LabelledPattern {
 public:
  explicit LabelledPattern(const PhantomOptions& options);

  // Label at normalized (x, y); 0 outside the object disc.
  uint8_t label_at(double x, double y) const {
    const Point p = make_point(x, y);
    if (p.r > kObjectRadius) return 0;
    return label_of_slot_[static_cast<size_t>(
        refine(pattern_.slot_at(p), p.r, y))];
  }

 private:
  // Points of slot `from` at or beyond `at` become slot `to`: radius r >= at
  // for a radial cut, else height y >= at.
  struct Cut {
    int from;
    bool radial;
    double at;
    int to;
  };

  int refine(int slot, double r, double y) const {
    for (const Cut& cut : cuts_) {
      if (slot == cut.from && (cut.radial ? r : y) >= cut.at) slot = cut.to;
    }
    return slot;
  }
  void assign_labels(int materials, Rng& rng);

  Pattern pattern_;
  std::vector<Cut> cuts_;
  std::vector<uint8_t> label_of_slot_;
};

int kind_index(PatternKind kind) { return static_cast<int>(kind); }

LabelledPattern::LabelledPattern(const PhantomOptions& options) {
  const uint64_t stream =
      mix64(options.seed ^
            (0x9E3779B97F4A7C15ULL *
             static_cast<uint64_t>(kind_index(options.kind) + 1))) ^
      mix64(static_cast<uint64_t>(options.materials));
  Rng rng(stream);
  const double f = kFeatureWidth * options.feature_scale;
  switch (options.kind) {
    case PatternKind::rings:
      build_rings(pattern_, rng, f, options.materials);
      break;
    case PatternKind::spokes:
      build_spokes(pattern_, rng, f, options.materials);
      break;
    case PatternKind::holes:
      build_holes(pattern_, rng, f, options.materials);
      break;
    case PatternKind::lattice:
      build_lattice(pattern_, rng, f, options.materials);
      break;
    case PatternKind::turbine:
      build_turbine(pattern_, rng, f, options.materials);
      break;
    case PatternKind::mixed:
      build_mixed(pattern_, rng, f, options.materials);
      break;
  }
  // Orientation varies through the builders' random phases and rotations.
  assign_labels(options.materials, rng);
}

void LabelledPattern::assign_labels(int materials, Rng& rng) {
  // Raster over the object disc. Area weight 1; volume weight x on the right
  // half (the body of revolution of make_phantom_3d uses x >= 0 as radius).
  const int n = kBalanceRaster;
  std::vector<int> slot(static_cast<size_t>(n) * n, -1);
  std::vector<double> ys(static_cast<size_t>(n) * n, 0.0);
  std::vector<double> rs(static_cast<size_t>(n) * n, 0.0);
  std::vector<double> vol_w(static_cast<size_t>(n) * n, 0.0);
  double area_total = 0.0, vol_total = 0.0;
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const double x = kObjectRadius * (2.0 * j + 1.0 - n) / n;
      const double y = kObjectRadius * (n - 1.0 - 2.0 * i) / n;
      const Point p = make_point(x, y);
      if (p.r > kObjectRadius) continue;
      const size_t at = static_cast<size_t>(i) * n + j;
      slot[at] = pattern_.slot_at(p);
      ys[at] = y;
      rs[at] = p.r;
      vol_w[at] = std::max(x, 0.0);
      area_total += 1.0;
      vol_total += vol_w[at];
    }
  }

  // A random order of the solid labels breaks ties, so seeds permute them.
  std::vector<int> label_order(static_cast<size_t>(materials - 1));
  std::iota(label_order.begin(), label_order.end(), 1);
  for (size_t k = label_order.size(); k > 1; --k) {
    std::swap(label_order[k - 1],
              label_order[static_cast<size_t>(rng.integer(0, int(k) - 1))]);
  }

  int slot_count = pattern_.slot_count();
  for (int round = 0;; ++round) {
    const auto s_count = static_cast<size_t>(slot_count);
    std::vector<double> area(s_count, 0.0), vol(s_count, 0.0);
    std::vector<char> touch(s_count * s_count, 0);
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        const size_t at = static_cast<size_t>(i) * n + j;
        const int s = slot[at];
        if (s < 0) continue;
        area[s] += 1.0 / area_total;
        vol[s] += vol_w[at] / vol_total;
        const int right = j + 1 < n ? slot[at + 1] : -1;
        const int down = i + 1 < n ? slot[at + n] : -1;
        for (int t : {right, down}) {
          if (t >= 0 && t != s) {
            touch[s * s_count + t] = touch[t * s_count + s] = 1;
          }
        }
      }
    }

    std::vector<int> label(s_count, -1);
    label[0] = 0;
    // Too little air: empty fluid slots, largest first.
    {
      double air_area = area[0], air_vol = vol[0];
      std::vector<int> fluids = pattern_.fluid_slots();
      std::stable_sort(fluids.begin(), fluids.end(), [&](int a, int b) {
        return area[a] + vol[a] > area[b] + vol[b];
      });
      for (int s : fluids) {
        if (air_area >= kTargetAirArea && air_vol >= kTargetAirVolume) break;
        label[s] = 0;
        air_area += area[s];
        air_vol += vol[s];
      }
    }
    // Largest first, each to the least filled label no neighbour has.
    std::vector<int> order;
    for (int s = 1; s < slot_count; ++s) {
      if (label[s] < 0) order.push_back(s);
    }
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return area[a] + vol[a] > area[b] + vol[b];
    });
    std::vector<double> label_area(static_cast<size_t>(materials), 0.0);
    std::vector<double> label_vol(static_cast<size_t>(materials), 0.0);
    for (int s : order) {
      int best = -1;
      for (int pass = 0; pass < 2 && best < 0; ++pass) {
        for (int l : label_order) {
          bool taken = false;
          if (pass == 0) {
            for (int t = 1; t < slot_count && !taken; ++t) {
              taken = touch[s * s_count + t] && label[t] == l;
            }
          }
          if (taken) continue;
          if (best < 0 || label_area[l] + label_vol[l] <
                              label_area[best] + label_vol[best]) {
            best = l;
          }
        }
      }
      label[s] = best;
      label_area[best] += area[s];
      label_vol[best] += vol[s];
    }

    bool short_label = false;
    for (int l = 1; l < materials; ++l) {
      short_label = short_label || label_area[l] < kTargetArea ||
                    label_vol[l] < kTargetVolume;
    }
    // Candidates: slots big enough to give two useful halves, largest first;
    // failing those (many materials), any slot of some size.
    std::vector<int> candidates;
    for (int s = 1; s < slot_count; ++s) {
      if (label[s] > 0 && area[s] >= 2.0 * kTargetArea &&
          vol[s] >= 2.0 * kTargetVolume) {
        candidates.push_back(s);
      }
    }
    if (candidates.empty()) {
      for (int s = 1; s < slot_count; ++s) {
        if (label[s] > 0 && area[s] >= 0.5 * kTargetArea && vol[s] > 0.0) {
          candidates.push_back(s);
        }
      }
    }
    std::stable_sort(candidates.begin(), candidates.end(), [&](int a, int b) {
      return area[a] + vol[a] > area[b] + vol[b];
    });
    if (!short_label || candidates.empty() || round >= kMaxSplits) {
      label_of_slot_.resize(s_count);
      for (size_t s = 0; s < s_count; ++s) {
        label_of_slot_[s] = static_cast<uint8_t>(label[s]);
      }
      return;
    }

    // Cut a slot in two halves of equal weight: the largest one whose halves
    // at its median radius both stay radially thick, else the largest at its
    // median height.
    int largest = candidates.front();
    const auto median = [&](const std::vector<double>& coord, double& lo,
                            double& mid, double& hi) {
      std::vector<std::pair<double, double>> values;
      double sum = 0.0;
      for (size_t at = 0; at < slot.size(); ++at) {
        if (slot[at] != largest) continue;
        const double w = 1.0 / area_total + vol_w[at] / vol_total;
        values.emplace_back(coord[at], w);
        sum += w;
      }
      std::sort(values.begin(), values.end());
      lo = values.front().first;
      hi = values.back().first;
      mid = hi;
      double running = 0.0;
      for (const auto& [v, w] : values) {
        running += w;
        if (running >= sum / 2.0) {
          mid = v;
          break;
        }
      }
    };
    double lo = 0.0, mid = 0.0, hi = 0.0;
    bool radial = false;
    for (int s : candidates) {
      largest = s;
      median(rs, lo, mid, hi);
      radial =
          mid - lo >= 1.5 * kFeatureWidth && hi - mid >= 1.5 * kFeatureWidth;
      if (radial) break;
    }
    if (!radial) {
      largest = candidates.front();
      median(ys, lo, mid, hi);
    }
    const int fresh = slot_count++;
    cuts_.push_back({largest, radial, mid, fresh});
    const std::vector<double>& coord = radial ? rs : ys;
    for (size_t at = 0; at < slot.size(); ++at) {
      if (slot[at] == largest && coord[at] >= mid) slot[at] = fresh;
    }
  }
}

void validate(const PhantomOptions& options, const char* what,
              int64_t max_side) {
  if (options.size < kMinPhantomSize) {
    std::ostringstream msg;
    msg << what << ": size " << options.size << " is too small; use "
        << kMinPhantomSize << " or more";
    throw std::invalid_argument(msg.str());
  }
  if (options.materials < kMinPhantomMaterials || options.materials > kMaxPhantomMaterials) {
    std::ostringstream msg;
    msg << what << ": materials " << options.materials
        << " is outside the supported range " << kMinPhantomMaterials << ".."
        << kMaxPhantomMaterials << " (labels 0..materials-1, 0 = air)";
    throw std::invalid_argument(msg.str());
  }
  if (!(options.feature_scale >= 1.0 && options.feature_scale <= kMaxFeatureScale)) {
    std::ostringstream msg;
    msg << what << ": feature_scale " << options.feature_scale
        << " is outside the supported range [1, " << kMaxFeatureScale << "]";
    throw std::invalid_argument(msg.str());
  }
  if (options.supersample < 1) {
    std::ostringstream msg;
    msg << what << ": supersample " << options.supersample
        << " must be 1 or more";
    throw std::invalid_argument(msg.str());
  }
  if (options.size * options.supersample > max_side) {
    std::ostringstream msg;
    msg << what
        << ": size * supersample = " << options.size * options.supersample
        << " exceeds " << max_side << "; use a smaller size or supersample";
    throw std::invalid_argument(msg.str());
  }
  if (kind_index(options.kind) < 0 ||
      kind_index(options.kind) >=
          static_cast<int>(pattern_kind_names().size())) {
    throw std::invalid_argument(std::string(what) +
                                ": invalid pattern kind value");
  }
}

// Normalized centre of index k of n along an axis: exactly antisymmetric
// (k and n-1-k give x and -x), so mirrored and quarter-turned grids agree.
double centre(int64_t k, int64_t n) {
  return static_cast<double>(2 * k + 1 - n) / static_cast<double>(n);
}

}  // namespace

PatternKind parse_pattern_kind(const std::string& name) {
  const auto names = pattern_kind_names();
  for (size_t k = 0; k < names.size(); ++k) {
    if (names[k] == name) return static_cast<PatternKind>(k);
  }
  std::string allowed;
  for (const auto& n : names) allowed += (allowed.empty() ? "" : ", ") + n;
  throw std::invalid_argument("unknown pattern kind '" + name +
                              "'; use one of: " + allowed);
}

std::vector<std::string> pattern_kind_names() {
  // Enum order.
  return {"rings", "spokes", "holes", "lattice", "turbine", "mixed"};
}

// The image has (size * supersample)^2 pixels. The geometry does not depend
// on the size, so recon::downsample_labels(image, 1, n, n, supersample)
// (recon/geometry/label_grid.h) gives a size x size phantom of the same object.
std::vector<uint8_t> make_phantom_2d(const PhantomOptions& options) {
  validate(options, "make_phantom_2d", kMaxSide2d);
  const LabelledPattern pattern(options);
  const int64_t n = options.size * options.supersample;
  std::vector<uint8_t> labels(static_cast<size_t>(n * n));
  for (int64_t i = 0; i < n; ++i) {
    const double y = -centre(i, n);  // row 0 at the top
    for (int64_t j = 0; j < n; ++j) {
      labels[static_cast<size_t>(i * n + j)] =
          pattern.label_at(centre(j, n), y);
    }
  }
  return labels;
}

// Voxel (k, i, j) has z = centre(k), y = -centre(i), x = centre(j) and takes
// the pattern's label at (r, z), r = sqrt(x^2 + y^2): the right half of the
// 2D pattern (columns = radius, rows = z, z up) spun about the z axis. The
// label along each slice is tabulated on a radial grid 8x finer than the
// voxels.
std::vector<uint8_t> make_phantom_3d(const PhantomOptions& options) {
  validate(options, "make_phantom_3d", kMaxSide3d);
  const LabelledPattern pattern(options);
  const int64_t n = options.size * options.supersample;
  const int64_t bins = 8 * n;
  const double dr = kObjectRadius / static_cast<double>(bins);
  std::vector<uint8_t> profile(static_cast<size_t>(bins));
  std::vector<uint8_t> labels(static_cast<size_t>(n * n * n), 0);
  for (int64_t k = 0; k < n; ++k) {
    const double z = centre(k, n);
    for (int64_t b = 0; b < bins; ++b) {
      profile[static_cast<size_t>(b)] =
          pattern.label_at((static_cast<double>(b) + 0.5) * dr, z);
    }
    uint8_t* slice = labels.data() + k * n * n;
    for (int64_t i = 0; i < n; ++i) {
      const double y = -centre(i, n);
      for (int64_t j = 0; j < n; ++j) {
        const double x = centre(j, n);
        const double r = std::sqrt(x * x + y * y);
        if (r * r + z * z > kObjectRadius * kObjectRadius) continue;
        const auto b =
            std::min<int64_t>(bins - 1, static_cast<int64_t>(r / dr));
        slice[i * n + j] = profile[static_cast<size_t>(b)];
      }
    }
  }
  return labels;
}

}  // namespace dxct::acquisition
