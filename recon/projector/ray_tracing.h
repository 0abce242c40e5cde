// Exact ray-voxel intersection lengths by regular tracking (3D DDA,
// Amanatides & Woo), shared by the CPU and CUDA projectors: this header
// compiles for both (DXCT_HD is __host__ __device__ under nvcc) and uses
// only plain structs and pointers.
//
// A 2D scan is the z = 0 plane of a one-slice volume: its rays have no z
// component and lie inside the slab, so the 3D traversal gives exactly the
// 2D intersection lengths.
#pragma once

#include <math.h>
#include <stdint.h>

#if defined(__CUDACC__)
#define DXCT_HD __host__ __device__
#else
#define DXCT_HD
#endif

namespace dxct::recon::kernel {

// The voxel grid as the kernels see it: sizes, voxel sizes in mm and the box
// [lo, lo + n v] along each axis. Axis 0 = x (columns), 1 = y (up, rows
// counted from the top), 2 = z (slices).
struct GridDesc {
  int64_t n[3];
  double v[3];
  double lo[3];
};

// One detector's worth of rays: vector geometry of a projection.
struct ProjectionDesc {
  double ray_or_src[3];
  double det[3];
  double u[3];
  double v[3];
};

struct Ray {
  double o[3];  // origin: pixel centre (parallel) or source (cone/fan)
  double d[3];  // unit direction
  double t_min, t_max;  // the segment of the line that is traced
};

DXCT_HD inline double dot3(const double* a, const double* b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

// The ray through the detector point det + a u + b v (a, b in pixels from
// the detector centre). Parallel rays are whole lines; divergent rays run
// from the source to that point.
DXCT_HD inline Ray make_ray_through(const ProjectionDesc& p, bool parallel, double a, double b) {
  double pixel[3];
  for (int k = 0; k < 3; ++k) pixel[k] = p.det[k] + a * p.u[k] + b * p.v[k];
  Ray r;
  if (parallel) {
    const double len = sqrt(dot3(p.ray_or_src, p.ray_or_src));
    for (int k = 0; k < 3; ++k) {
      r.o[k] = pixel[k];
      r.d[k] = p.ray_or_src[k] / len;
    }
    r.t_min = -1e300;
    r.t_max = 1e300;
  } else {
    double dir[3];
    for (int k = 0; k < 3; ++k) dir[k] = pixel[k] - p.ray_or_src[k];
    const double len = sqrt(dot3(dir, dir));
    for (int k = 0; k < 3; ++k) {
      r.o[k] = p.ray_or_src[k];
      r.d[k] = dir[k] / len;
    }
    r.t_min = 0.0;
    r.t_max = len;
  }
  return r;
}

// The ray through the centre of detector pixel (row, col).
DXCT_HD inline Ray make_ray(const ProjectionDesc& p, bool parallel,
                            int64_t row, int64_t col, int64_t rows,
                            int64_t cols) {
  return make_ray_through(p, parallel, static_cast<double>(col) - 0.5 * static_cast<double>(cols - 1),
                          static_cast<double>(row) - 0.5 * static_cast<double>(rows - 1));
}

// Calls visit(voxel_index, length_mm) for every voxel the ray crosses with a
// positive length, in order along the ray. voxel_index is the row-major index
// (slice, row, col) with row 0 at the top. Rays that miss the box, or lie on
// its upper faces (the box is half-open, like the voxels), visit nothing.
template <class Visit>
DXCT_HD inline void trace(const GridDesc& g, const Ray& r, Visit&& visit) {
  double t0 = r.t_min, t1 = r.t_max;
  for (int a = 0; a < 3; ++a) {
    const double hi = g.lo[a] + static_cast<double>(g.n[a]) * g.v[a];
    if (r.d[a] == 0.0) {
      if (r.o[a] < g.lo[a] || r.o[a] >= hi) return;
    } else {
      double ta = (g.lo[a] - r.o[a]) / r.d[a];
      double tb = (hi - r.o[a]) / r.d[a];
      if (ta > tb) {
        const double s = ta;
        ta = tb;
        tb = s;
      }
      if (ta > t0) t0 = ta;
      if (tb < t1) t1 = tb;
    }
  }
  if (!(t0 < t1)) return;

  // Start cell: the cell that holds the middle of the first tiny step, which
  // is robust for rays entering exactly through an edge or a corner.
  int64_t cell[3];
  int64_t step[3];
  double t_next[3], t_delta[3];
  for (int a = 0; a < 3; ++a) {
    const double x = r.o[a] + t0 * r.d[a];
    double f = (x - g.lo[a]) / g.v[a];
    int64_t c = static_cast<int64_t>(floor(f));
    if (c < 0) c = 0;
    if (c > g.n[a] - 1) c = g.n[a] - 1;
    cell[a] = c;
    if (r.d[a] > 0.0) {
      step[a] = 1;
      t_delta[a] = g.v[a] / r.d[a];
      t_next[a] = (g.lo[a] + static_cast<double>(c + 1) * g.v[a] - r.o[a]) / r.d[a];
    } else if (r.d[a] < 0.0) {
      step[a] = -1;
      t_delta[a] = -g.v[a] / r.d[a];
      t_next[a] = (g.lo[a] + static_cast<double>(c) * g.v[a] - r.o[a]) / r.d[a];
    } else {
      step[a] = 0;
      t_delta[a] = 1e300;
      t_next[a] = 1e300;
    }
  }

  // The voxel index moves by a fixed stride per step along each axis (rows
  // are counted from the top, so a step up in y is a step back in rows).
  const int64_t nx = g.n[0], ny = g.n[1];
  const int64_t stride[3] = {step[0], -step[1] * nx, step[2] * nx * ny};
  int64_t index = (cell[2] * ny + (ny - 1 - cell[1])) * nx + cell[0];
  int64_t remaining[3];
  for (int a = 0; a < 3; ++a) {
    remaining[a] = step[a] > 0 ? g.n[a] - 1 - cell[a] : (step[a] < 0 ? cell[a] : 0);
  }
  double t = t0;
  const int64_t max_steps = g.n[0] + g.n[1] + g.n[2] + 3;
  for (int64_t s = 0; s < max_steps; ++s) {
    int a = t_next[1] < t_next[0] ? 1 : 0;
    if (t_next[2] < t_next[a]) a = 2;
    const double t_end = t_next[a] < t1 ? t_next[a] : t1;
    if (t_end > t) {
      visit(index, t_end - t);
      t = t_end;
    }
    if (t_end >= t1 || remaining[a] == 0) return;
    --remaining[a];
    index += stride[a];
    t_next[a] += t_delta[a];
  }
}

// Detector pixel (row, col) as su x sv sub-rays (ProjectionGeometry::subrays:
// su along u, sv along v; 1 x 1 is the centre ray): calls visit(voxel_index,
// length_mm / (su sv)) for every voxel each sub-ray crosses, so the visits
// sum to the mean of the sub-rays' line integrals. A voxel that several
// sub-rays cross is visited once per sub-ray (pixel_row.h merges them).
template <class Visit>
DXCT_HD inline void trace_pixel(const GridDesc& g, const ProjectionDesc& p, bool parallel, int64_t row,
                                int64_t col, int64_t rows, int64_t cols, int su, int sv, Visit&& visit) {
  if (su == 1 && sv == 1) {
    trace(g, make_ray(p, parallel, row, col, rows, cols), visit);
    return;
  }
  const double a0 = static_cast<double>(col) - 0.5 * static_cast<double>(cols - 1);
  const double b0 = static_cast<double>(row) - 0.5 * static_cast<double>(rows - 1);
  const double w = 1.0 / (static_cast<double>(su) * static_cast<double>(sv));
  for (int j = 0; j < sv; ++j) {
    const double b = b0 + (static_cast<double>(j) + 0.5) / static_cast<double>(sv) - 0.5;
    for (int i = 0; i < su; ++i) {
      const double a = a0 + (static_cast<double>(i) + 0.5) / static_cast<double>(su) - 0.5;
      trace(g, make_ray_through(p, parallel, a, b), [&](int64_t index, double len) { visit(index, w * len); });
    }
  }
}

}  // namespace dxct::recon::kernel
