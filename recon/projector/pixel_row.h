// One detector pixel's row of the system matrix when it is modelled by
// several sub-rays (ProjectionGeometry::subrays): the sub-rays' visits of
// kernel::trace_pixel merged per voxel, so that the row holds each voxel
// once, with the mean of the sub-rays' lengths. The squared-length back
// projection (A o A)^T w needs the merged row (the square of a sum is not the
// sum of the squares); the matrix rows store it. CPU only.
//
// The visits are summed per voxel in a small open-addressing table as they
// come (in sub-ray order, so the sums are the same on every run), and only
// the distinct voxels are sorted: 4 x 4 sub-rays through 64^3 voxels visit
// each voxel of the pixel's strip about 8 times, and sorting every visit
// took most of a live view's preparation (BM_ViewRowsSubrays3d,
// bench/step_bench.cpp).
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "recon/geometry/geometry.h"
#include "recon/projector/ray_tracing.h"

namespace dxct::recon {

// Sub-rays along u and v for a geometry: subrays x subrays, 2D subrays x 1.
inline int subrays_u(const ProjectionGeometry& g) { return g.subrays; }
inline int subrays_v(const ProjectionGeometry& g) { return is_2d(g.type) ? 1 : g.subrays; }

// A reusable buffer (one per thread) that traces one pixel's row at a time.
class PixelRow {
 public:
  using Entry = std::pair<int64_t, double>;  // (voxel, length in mm)

  // Traces pixel (r, c) as su x sv sub-rays; entries() then holds each voxel
  // once, sorted by voxel, or in order along the ray when the pixel is one
  // ray.
  void trace(const kernel::GridDesc& grid, const kernel::ProjectionDesc& projection, bool parallel, int64_t r,
             int64_t c, int64_t rows, int64_t cols, int su, int sv) {
    clear();
    if (su * sv == 1) {  // one ray visits each voxel once
      kernel::trace_pixel(grid, projection, parallel, r, c, rows, cols, 1, 1,
                          [&](int64_t i, double len) { entries_.emplace_back(i, len); });
      return;
    }
    if (table_.empty()) table_.assign(kInitialSlots, 0);
    kernel::trace_pixel(grid, projection, parallel, r, c, rows, cols, su, sv,
                        [&](int64_t i, double len) { add(i, len); });
    std::sort(entries_.begin(), entries_.end(), [](const Entry& x, const Entry& y) { return x.first < y.first; });
  }

  const std::vector<Entry>& entries() const { return entries_; }

 private:
  static constexpr size_t kInitialSlots = 1024;  // a power of two

  size_t home(int64_t voxel) const {
    // Multiplicative (Fibonacci) hashing: bits 32 and up of the product,
    // which mix every bit of the voxel index; table_.size() is a power of two.
    const uint64_t h = static_cast<uint64_t>(voxel) * 0x9E3779B97F4A7C15ull;
    return static_cast<size_t>(h >> 32) & (table_.size() - 1);
  }

  void add(int64_t voxel, double len) {
    size_t s = home(voxel);
    for (; table_[s] != 0; s = (s + 1) & (table_.size() - 1)) {
      Entry& e = entries_[table_[s] - 1];
      if (e.first == voxel) {
        e.second += len;
        return;
      }
    }
    entries_.emplace_back(voxel, len);
    table_[s] = static_cast<uint32_t>(entries_.size());
    slots_.push_back(s);
    if (2 * entries_.size() > table_.size()) grow();
  }

  // Twice the slots, every entry placed again (at most half full).
  void grow() {
    table_.assign(2 * table_.size(), 0);
    slots_.clear();
    for (size_t k = 0; k < entries_.size(); ++k) {
      size_t s = home(entries_[k].first);
      while (table_[s] != 0) s = (s + 1) & (table_.size() - 1);
      table_[s] = static_cast<uint32_t>(k + 1);
      slots_.push_back(s);
    }
  }

  // Empties the slots the last pixel used, not the whole table.
  void clear() {
    for (size_t s : slots_) table_[s] = 0;
    slots_.clear();
    entries_.clear();
  }

  std::vector<Entry> entries_;
  // Entry position + 1; 0: empty. A pixel's distinct voxels are at most
  // kMaxSubrays^2 rays' worth (a few million), far below 2^32.
  std::vector<uint32_t> table_;
  std::vector<size_t> slots_;    // the slots in use
};

}  // namespace dxct::recon
