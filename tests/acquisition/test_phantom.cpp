// Tests for acquisition/simulation/phantom.cpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "acquisition/simulation/phantom.h"
#include "recon/geometry/label_grid.h"

namespace dxct::acquisition {
namespace {

constexpr double kObjectRadius = 0.9;

const std::vector<PatternKind>& all_kinds() {
  static const std::vector<PatternKind> kinds = {
      PatternKind::rings,   PatternKind::spokes,  PatternKind::holes,
      PatternKind::lattice, PatternKind::turbine, PatternKind::mixed};
  return kinds;
}

std::string name_of(PatternKind kind) {
  return pattern_kind_names()[static_cast<size_t>(kind)];
}

PhantomOptions options(PatternKind kind, int64_t size, int materials,
                       uint64_t seed) {
  PhantomOptions o;
  o.kind = kind;
  o.size = size;
  o.materials = materials;
  o.seed = seed;
  return o;
}

// Pixel-centre coordinate in [-1, 1] of index k of n (x along columns; rows
// and z use the same formula, rows negated because row 0 is at the top).
double centre(int64_t k, int64_t n) {
  return static_cast<double>(2 * k + 1 - n) / static_cast<double>(n);
}

bool in_disc(int64_t i, int64_t j, int64_t n) {
  const double x = centre(j, n), y = centre(i, n);
  return x * x + y * y <= kObjectRadius * kObjectRadius;
}

// Per-label pixel counts inside the object disc, and the disc's pixel count.
std::vector<int64_t> disc_counts(const std::vector<uint8_t>& image, int64_t n,
                                 int materials, int64_t& disc) {
  std::vector<int64_t> counts(static_cast<size_t>(materials), 0);
  disc = 0;
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < n; ++j) {
      if (!in_disc(i, j, n)) continue;
      ++disc;
      ++counts[image[static_cast<size_t>(i * n + j)]];
    }
  }
  return counts;
}

double mismatch_fraction(const std::vector<uint8_t>& a,
                         const std::vector<uint8_t>& b) {
  int64_t differ = 0;
  for (size_t k = 0; k < a.size(); ++k) differ += a[k] != b[k];
  return static_cast<double>(differ) / static_cast<double>(a.size());
}

TEST(PatternKind, NamesRoundTrip) {
  const auto names = pattern_kind_names();
  ASSERT_EQ(names.size(), all_kinds().size());
  for (PatternKind kind : all_kinds()) {
    EXPECT_EQ(parse_pattern_kind(name_of(kind)), kind);
  }
}

TEST(PatternKind, UnknownNameListsAllowed) {
  try {
    parse_pattern_kind("ringz");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("'ringz'"), std::string::npos) << what;
    for (const auto& name : pattern_kind_names()) {
      EXPECT_NE(what.find(name), std::string::npos) << what;
    }
  }
}

TEST(Phantom2d, SameSeedSamePhantom) {
  for (PatternKind kind : all_kinds()) {
    const auto o = options(kind, 96, 6, 42);
    EXPECT_EQ(make_phantom_2d(o), make_phantom_2d(o)) << name_of(kind);
  }
}

TEST(Phantom2d, DifferentSeedsDiffer) {
  for (PatternKind kind : all_kinds()) {
    const auto a = make_phantom_2d(options(kind, 128, 6, 1));
    const auto b = make_phantom_2d(options(kind, 128, 6, 2));
    EXPECT_GT(mismatch_fraction(a, b), 0.05) << name_of(kind);
  }
}

TEST(Phantom2d, KindsDiffer) {
  std::vector<std::vector<uint8_t>> images;
  for (PatternKind kind : all_kinds()) {
    images.push_back(make_phantom_2d(options(kind, 96, 6, 3)));
  }
  for (size_t a = 0; a < images.size(); ++a) {
    for (size_t b = a + 1; b < images.size(); ++b) {
      EXPECT_GT(mismatch_fraction(images[a], images[b]), 0.05)
          << name_of(all_kinds()[a]) << " vs " << name_of(all_kinds()[b]);
    }
  }
}

TEST(Phantom2d, SizeRangeAndAirOutsideObject) {
  for (PatternKind kind : all_kinds()) {
    for (int64_t n : {16, 50, 128}) {
      const auto image = make_phantom_2d(options(kind, n, 5, 7));
      ASSERT_EQ(image.size(), static_cast<size_t>(n * n));
      for (int64_t i = 0; i < n; ++i) {
        for (int64_t j = 0; j < n; ++j) {
          const uint8_t l = image[static_cast<size_t>(i * n + j)];
          ASSERT_LT(l, 5) << name_of(kind);
          if (!in_disc(i, j, n)) {
            ASSERT_EQ(l, 0) << name_of(kind) << " at " << i << "," << j;
          }
        }
      }
    }
  }
}

// Every label 0..m-1 covers at least 2% of the object disc (label 0: air
// inside the object: holes, gaps, channels).
TEST(Phantom2d, AllLabelsPresentWithMinimumArea) {
  for (PatternKind kind : all_kinds()) {
    for (int materials : {2, 3, 6, 7}) {
      for (uint64_t seed = 0; seed < 8; ++seed) {
        const int64_t n = 128;
        const auto image = make_phantom_2d(options(kind, n, materials, seed));
        int64_t disc = 0;
        const auto counts = disc_counts(image, n, materials, disc);
        for (int l = 0; l < materials; ++l) {
          EXPECT_GE(static_cast<double>(counts[l]),
                    0.02 * static_cast<double>(disc))
              << name_of(kind) << " m=" << materials << " seed=" << seed
              << " label " << l;
        }
      }
    }
  }
}

TEST(Phantom2d, ManyMaterialsAllPresent) {
  for (PatternKind kind : all_kinds()) {
    for (int materials : {10, 16}) {
      const int64_t n = 128;
      const auto image = make_phantom_2d(options(kind, n, materials, 5));
      int64_t disc = 0;
      const auto counts = disc_counts(image, n, materials, disc);
      for (int l = 0; l < materials; ++l) {
        EXPECT_GE(static_cast<double>(counts[l]),
                  0.01 * static_cast<double>(disc))
            << name_of(kind) << " m=" << materials << " label " << l;
      }
    }
  }
}

// Features are about 3 pixels or wider at size 128: nearly every pixel lies in
// a 2 x 2 block of its own label. What is left are the staircase corners of
// point-sampled boundaries (1-pixel-wide walls would leave 15-20% out).
double thin_fraction(const std::vector<uint8_t>& im, int64_t n) {
  const auto at = [&](int64_t i, int64_t j) {
    return im[static_cast<size_t>(i * n + j)];
  };
  int64_t thin = 0, disc = 0;
  for (int64_t i = 1; i + 1 < n; ++i) {
    for (int64_t j = 1; j + 1 < n; ++j) {
      if (!in_disc(i, j, n)) continue;
      ++disc;
      const uint8_t c = at(i, j);
      bool in_block = false;
      for (int64_t a = i - 1; a <= i && !in_block; ++a) {
        for (int64_t b = j - 1; b <= j && !in_block; ++b) {
          in_block = at(a, b) == c && at(a + 1, b) == c && at(a, b + 1) == c &&
                     at(a + 1, b + 1) == c;
        }
      }
      thin += !in_block;
    }
  }
  return static_cast<double>(thin) / static_cast<double>(disc);
}

TEST(Phantom2d, FeaturesResolvable) {
  for (PatternKind kind : all_kinds()) {
    for (uint64_t seed = 0; seed < 6; ++seed) {
      EXPECT_LT(
          thin_fraction(make_phantom_2d(options(kind, 128, 6, seed)), 128),
          0.025)
          << name_of(kind) << " seed=" << seed;
      EXPECT_LT(
          thin_fraction(make_phantom_2d(options(kind, 128, 7, seed)), 128),
          0.025)
          << name_of(kind) << " m=7 seed=" << seed;
    }
    EXPECT_LT(thin_fraction(make_phantom_2d(options(kind, 256, 6, 0)), 256),
              0.008)
        << name_of(kind) << " at 256";
  }
}

// Which labels share a pixel edge.
std::vector<std::vector<bool>> touching(const std::vector<uint8_t>& im,
                                        int64_t n, int materials) {
  std::vector<std::vector<bool>> t(
      static_cast<size_t>(materials),
      std::vector<bool>(static_cast<size_t>(materials), false));
  for (int64_t i = 0; i + 1 < n; ++i) {
    for (int64_t j = 0; j + 1 < n; ++j) {
      const uint8_t c = im[static_cast<size_t>(i * n + j)];
      for (uint8_t d : {im[static_cast<size_t>(i * n + j + 1)],
                        im[static_cast<size_t>((i + 1) * n + j)]}) {
        t[c][d] = t[d][c] = true;
      }
    }
  }
  return t;
}

// In `mixed` each material touches at least two others (three on average),
// and solid materials whose labels are not adjacent (|a - b| >= 2) touch.
TEST(Phantom2d, MixedMaterialsTouchManyOthers) {
  const int m = 6;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    const int64_t n = 128;
    const auto t = touching(
        make_phantom_2d(options(PatternKind::mixed, n, m, seed)), n, m);
    int far_pairs = 0, contacts = 0;
    for (int a = 0; a < m; ++a) {
      int others = 0;
      for (int b = 0; b < m; ++b) {
        if (b == a || !t[a][b]) continue;
        ++others;
        if (a >= 1 && b > a + 1) ++far_pairs;
      }
      contacts += others;
      EXPECT_GE(others, 2) << "seed " << seed << " label " << a;
    }
    EXPECT_GE(contacts, 3 * m) << "seed " << seed;
    EXPECT_GE(far_pairs, 2) << "seed " << seed;
  }
}

// The geometry is fixed in normalized coordinates whatever the size, so a
// finer rendering block-reduced matches the coarse one up to boundary pixels.
TEST(Phantom2d, SupersampleAndSizeGiveTheSameObject) {
  for (PatternKind kind : all_kinds()) {
    auto o = options(kind, 128, 6, 11);
    const auto coarse = make_phantom_2d(o);
    o.supersample = 2;
    const auto fine = make_phantom_2d(o);
    ASSERT_EQ(fine.size(), static_cast<size_t>(256 * 256));
    const auto reduced = recon::downsample_labels(fine, 1, 256, 256, 2);
    EXPECT_LT(mismatch_fraction(reduced, coarse), 0.06) << name_of(kind);

    const auto big = make_phantom_2d(options(kind, 256, 6, 11));
    EXPECT_EQ(big, fine) << name_of(kind)
                         << ": size 256 and 128 x 2 should render alike";
  }
}

TEST(Phantom2d, RejectsBadOptions) {
  const auto expect_throw = [](PhantomOptions o, const std::string& needle) {
    try {
      make_phantom_2d(o);
      FAIL() << "expected std::invalid_argument for " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
          << e.what();
    }
  };
  auto o = options(PatternKind::rings, 64, 6, 0);
  o.materials = 1;
  expect_throw(o, "materials 1");
  o.materials = 17;
  expect_throw(o, "materials 17");
  o = options(PatternKind::rings, 8, 6, 0);
  expect_throw(o, "size 8");
  o = options(PatternKind::rings, 64, 6, 0);
  o.supersample = 0;
  expect_throw(o, "supersample 0");
}

// ------------------------------------------------------------------ 3D

struct Volume {
  int64_t n;
  std::vector<uint8_t> v;
  uint8_t at(int64_t k, int64_t i, int64_t j) const {
    return v[static_cast<size_t>((k * n + i) * n + j)];
  }
};

Volume volume(PatternKind kind, int64_t n, int materials, uint64_t seed) {
  return {n, make_phantom_3d(options(kind, n, materials, seed))};
}

TEST(Phantom3d, SizeRangeDeterminism) {
  for (PatternKind kind : all_kinds()) {
    const Volume a = volume(kind, 40, 7, 4);
    ASSERT_EQ(a.v.size(), static_cast<size_t>(40 * 40 * 40));
    EXPECT_TRUE(
        std::all_of(a.v.begin(), a.v.end(), [](uint8_t l) { return l < 7; }));
    EXPECT_EQ(a.v, volume(kind, 40, 7, 4).v) << name_of(kind);
    EXPECT_NE(a.v, volume(kind, 40, 7, 5).v) << name_of(kind);
    // Supersampling renders the same object on the finer grid.
    auto o = options(kind, 20, 7, 4);
    o.supersample = 2;
    EXPECT_EQ(make_phantom_3d(o), a.v) << name_of(kind);
  }
}

// All 7 labels in the body of revolution, each at least 1.5% of the object
// (the ball of radius 0.9 that the object disc sweeps), and air outside it.
TEST(Phantom3d, SevenMaterialsAllPresent) {
  const int64_t n = 64;
  for (PatternKind kind : all_kinds()) {
    for (uint64_t seed = 0; seed < 3; ++seed) {
      const Volume vol = volume(kind, n, 7, seed);
      std::vector<int64_t> counts(7, 0);
      int64_t ball = 0;
      for (int64_t k = 0; k < n; ++k) {
        for (int64_t i = 0; i < n; ++i) {
          for (int64_t j = 0; j < n; ++j) {
            const double x = centre(j, n), y = centre(i, n), z = centre(k, n);
            const uint8_t l = vol.at(k, i, j);
            if (x * x + y * y + z * z > kObjectRadius * kObjectRadius) {
              ASSERT_EQ(l, 0) << name_of(kind);
              continue;
            }
            ++ball;
            ++counts[l];
          }
        }
      }
      for (int l = 0; l < 7; ++l) {
        EXPECT_GE(static_cast<double>(counts[l]),
                  0.015 * static_cast<double>(ball))
            << name_of(kind) << " seed=" << seed << " label " << l;
      }
    }
  }
}

// Quarter turns and mirrors about z map the voxel grid onto itself and keep
// every radius, so they must leave the volume exactly unchanged.
TEST(Phantom3d, ExactQuarterTurnAndMirrorSymmetry) {
  const int64_t n = 48;
  for (PatternKind kind : all_kinds()) {
    const Volume vol = volume(kind, n, 7, 2);
    for (int64_t k = 0; k < n; ++k) {
      for (int64_t i = 0; i < n; ++i) {
        for (int64_t j = 0; j < n; ++j) {
          const uint8_t l = vol.at(k, i, j);
          ASSERT_EQ(l, vol.at(k, j, n - 1 - i)) << name_of(kind);  // 90 deg
          ASSERT_EQ(l, vol.at(k, i, n - 1 - j)) << name_of(kind);  // mirror
          ASSERT_EQ(l, vol.at(k, n - 1 - i, j)) << name_of(kind);
        }
      }
    }
  }
}

// Any rotation about z: the label at (x, y, z) equals the label at the
// rotated (x', y', z) up to rasterization: one of the four voxels around the
// rotated point carries it.
TEST(Phantom3d, RotationalSymmetryAnyAngle) {
  const int64_t n = 96;
  for (PatternKind kind : all_kinds()) {
    const Volume vol = volume(kind, n, 7, 1);
    for (double angle : {0.3, 1.1, 2.0}) {
      const double c = std::cos(angle), s = std::sin(angle);
      int64_t differ = 0, object = 0;
      for (int64_t k = 0; k < n; ++k) {
        for (int64_t i = 0; i < n; ++i) {
          for (int64_t j = 0; j < n; ++j) {
            const uint8_t l = vol.at(k, i, j);
            if (l == 0) continue;
            const double x = centre(j, n), y = -centre(i, n);
            const double xr = c * x - s * y, yr = s * x + c * y;
            // Continuous voxel indices of the rotated point.
            const double jf = (xr * n + n - 1) / 2.0;
            const double if_ = (-yr * n + n - 1) / 2.0;
            const auto j0 = static_cast<int64_t>(std::floor(jf));
            const auto i0 = static_cast<int64_t>(std::floor(if_));
            if (j0 < 0 || i0 < 0 || j0 + 1 >= n || i0 + 1 >= n) continue;
            ++object;
            const bool found =
                vol.at(k, i0, j0) == l || vol.at(k, i0, j0 + 1) == l ||
                vol.at(k, i0 + 1, j0) == l || vol.at(k, i0 + 1, j0 + 1) == l;
            differ += !found;
          }
        }
      }
      EXPECT_LT(static_cast<double>(differ),
                0.002 * static_cast<double>(object))
          << name_of(kind) << " angle " << angle << ": " << differ << " of "
          << object;
    }
  }
}

// The meridian half-plane (x >= 0, y ~ 0) is the right half of the 2D
// pattern, with the pattern's rows as z (row 0 = top = largest z).
TEST(Phantom3d, MeridianIsTheRightHalfOfThe2dPattern) {
  const int64_t n = 64;
  for (PatternKind kind : all_kinds()) {
    const auto o = options(kind, n, 7, 9);
    const Volume vol{n, make_phantom_3d(o)};
    const auto image = make_phantom_2d(o);
    int64_t differ = 0, total = 0;
    for (int64_t k = 0; k < n; ++k) {
      for (int64_t j = n / 2; j < n; ++j) {
        const uint8_t l3 = vol.at(k, n / 2, j);
        const uint8_t l2 = image[static_cast<size_t>((n - 1 - k) * n + j)];
        if (l3 == 0 && l2 == 0) continue;
        ++total;
        differ += l3 != l2;
      }
    }
    EXPECT_LT(static_cast<double>(differ), 0.05 * static_cast<double>(total))
        << name_of(kind);
  }
}

// Fraction of pixels whose right or lower neighbour has another label.
double boundary_fraction(const std::vector<uint8_t>& img, int64_t n) {
  int64_t b = 0;
  for (int64_t i = 0; i + 1 < n; ++i)
    for (int64_t j = 0; j + 1 < n; ++j) {
      const uint8_t l = img[static_cast<size_t>(i * n + j)];
      if (l != img[static_cast<size_t>(i * n + j + 1)] || l != img[static_cast<size_t>((i + 1) * n + j)]) ++b;
    }
  return static_cast<double>(b) / static_cast<double>(n * n);
}

TEST(FeatureScale, CoarserFeaturesSameSizeAllLabels) {
  PhantomOptions o;
  o.size = 96;
  o.materials = 6;
  o.seed = 3;
  const auto fine = make_phantom_2d(o);
  o.feature_scale = 3.0;
  const auto coarse = make_phantom_2d(o);
  ASSERT_EQ(coarse.size(), fine.size());
  EXPECT_LT(boundary_fraction(coarse, 96), 0.6 * boundary_fraction(fine, 96));
  std::set<uint8_t> labels(coarse.begin(), coarse.end());
  EXPECT_EQ(labels.size(), 6u);
  EXPECT_EQ(make_phantom_2d(o), coarse);  // deterministic
  o.feature_scale = 0.5;
  EXPECT_THROW(make_phantom_2d(o), std::invalid_argument);
}

TEST(FeatureScale, Works3d) {
  PhantomOptions o;
  o.size = 48;
  o.materials = 7;
  o.feature_scale = 2.0;
  const auto v = make_phantom_3d(o);
  ASSERT_EQ(v.size(), static_cast<size_t>(48 * 48 * 48));
  std::set<uint8_t> labels(v.begin(), v.end());
  EXPECT_EQ(labels.size(), 7u);
}

}  // namespace
}  // namespace dxct::acquisition
