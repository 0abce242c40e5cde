#include "recon/solvers/fbp_solver.h"

#include <cmath>
#include <stdexcept>
#include <vector>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/solvers/measured_rays.h"

namespace dxct::recon {

namespace {

constexpr double kPi = 3.14159265358979323846;

struct Vec3 {
  double x, y, z;
};
Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
double norm(Vec3 a) { return std::sqrt(dot(a, a)); }

// One projection's frame: detector origin, unit axes, pixel sizes, normal.
struct Frame {
  Vec3 src_or_ray, det, u_hat, v_hat, n_hat;
  double du, dv;
  double so = 1.0, sd = 1.0;  // divergent: source-origin, source-detector
  double a0 = 0.0, b0 = 0.0;  // principal point in detector coordinates (mm)
};

Frame make_frame(const ProjectionVector& pv, bool parallel) {
  Frame f;
  f.src_or_ray = {pv[0], pv[1], pv[2]};
  f.det = {pv[3], pv[4], pv[5]};
  const Vec3 u{pv[6], pv[7], pv[8]}, v{pv[9], pv[10], pv[11]};
  f.du = norm(u);
  f.dv = norm(v);
  f.u_hat = (1.0 / f.du) * u;
  f.v_hat = (1.0 / f.dv) * v;
  f.n_hat = cross(f.u_hat, f.v_hat);
  f.n_hat = (1.0 / norm(f.n_hat)) * f.n_hat;
  if (parallel) {
    if (dot(f.n_hat, f.src_or_ray) < 0) f.n_hat = -1.0 * f.n_hat;
  } else {
    if (dot(f.det - f.src_or_ray, f.n_hat) < 0) f.n_hat = -1.0 * f.n_hat;
    f.sd = dot(f.det - f.src_or_ray, f.n_hat);
    f.so = -dot(f.src_or_ray, f.n_hat);
    if (!(f.so > 0)) {
      throw std::invalid_argument("FDK needs the origin between source and detector");
    }
    const Vec3 principal = f.src_or_ray + f.sd * f.n_hat;
    f.a0 = dot(principal - f.det, f.u_hat);
    f.b0 = dot(principal - f.det, f.v_hat);
  }
  return f;
}

// One detector row's data with its left-out pixels (weight 0: masked,
// dead, saturated) filled in linearly from the nearest measured pixels on
// either side (the nearest one at the row's ends; 0 where none is), since
// the filter and the back projection take every pixel as measured. The
// weights' other values do not enter: FBP has no use for them.
std::vector<double> filled_row(const double* tau, const float* weight, int64_t cols) {
  std::vector<double> row(tau, tau + cols);
  int64_t last = -1;  // the last measured pixel before j
  for (int64_t j = 0; j < cols; ++j) {
    if (weight[j] > 0) {
      last = j;
      continue;
    }
    int64_t next = j + 1;
    while (next < cols && !(weight[next] > 0)) ++next;
    for (int64_t k = j; k < next; ++k) {
      if (last < 0 && next >= cols) {
        row[k] = 0.0;
      } else if (last < 0) {
        row[k] = tau[next];
      } else if (next >= cols) {
        row[k] = tau[last];
      } else {
        const double t = static_cast<double>(k - last) / static_cast<double>(next - last);
        row[k] = (1.0 - t) * tau[last] + t * tau[next];
      }
    }
    j = next - 1;
  }
  return row;
}

}  // namespace

FbpResult reconstruct_fbp(const Problem& problem) {
  const Projector& a = *problem.projector;
  const ProjectionGeometry& g = a.geometry();
  const VolumeGeometry& vol = a.volume();
  const bool parallel = is_parallel(g.type);
  const int64_t np = g.projection_count(), rows = g.rows, cols = g.cols;
  std::vector<Frame> frames;
  for (const auto& pv : g.vectors) frames.push_back(make_frame(pv, parallel));

  const Problem ready = prepared(problem);
  require_measured_rays(a.back(ready.weights).sum().item<double>());
  const at::Tensor tau_t = ready.tau.to(at::kDouble).contiguous();
  const double* tau = tau_t.data_ptr<double>();
  const float* ray_weight = ready.weights.data_ptr<float>();
  std::vector<double> filtered(static_cast<size_t>(g.ray_count()), 0.0);

  // Weight and filter every detector row (in isocentre coordinates).
  tbb::parallel_for(int64_t(0), np * rows, [&](int64_t pr) {
    const int64_t p = pr / rows, row = pr % rows;
    const Frame& f = frames[p];
    const double mag = parallel ? 1.0 : f.sd / f.so;
    const double tau_step = f.du / mag;  // pixel pitch at the origin
    std::vector<double> weighted(static_cast<size_t>(cols));
    const std::vector<double> measured = filled_row(tau + (p * rows + row) * cols, ray_weight + (p * rows + row) * cols, cols);
    const double b = (static_cast<double>(row) - 0.5 * (rows - 1)) * f.dv;
    for (int64_t j = 0; j < cols; ++j) {
      double w = 1.0;
      if (!parallel) {
        const double aa = ((static_cast<double>(j) - 0.5 * (cols - 1)) * f.du - f.a0) / mag;
        const double bb = (b - f.b0) / mag;
        w = f.so / std::sqrt(f.so * f.so + aa * aa + bb * bb);
      }
      weighted[j] = w * measured[j];
    }
    for (int64_t j = 0; j < cols; ++j) {
      double sum = weighted[j] / (4.0 * tau_step * tau_step);
      for (int64_t k = (j % 2 == 0 ? 1 : 0); k < cols; k += 2) {
        const int64_t d = j - k;  // odd offsets only
        if (d == 0) continue;
        sum -= weighted[k] / (kPi * kPi * static_cast<double>(d * d) * tau_step * tau_step);
      }
      filtered[(p * rows + row) * cols + j] = sum * tau_step;
    }
  });

  // Voxel-driven weighted back projection with bilinear interpolation.
  at::Tensor out = at::zeros({vol.nz, vol.ny, vol.nx}, at::kFloat);
  float* op = out.data_ptr<float>();
  const double scale = kPi / static_cast<double>(np);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, vol.voxel_count(), 512),
                    [&](const tbb::blocked_range<int64_t>& range) {
    for (int64_t idx = range.begin(); idx != range.end(); ++idx) {
      const int64_t j = idx % vol.nx, i = (idx / vol.nx) % vol.ny, k = idx / (vol.nx * vol.ny);
      const Vec3 x{(j - 0.5 * (vol.nx - 1)) * vol.vx_mm, (0.5 * (vol.ny - 1) - i) * vol.vy_mm,
                   (k - 0.5 * (vol.nz - 1)) * vol.vz_mm};
      double sum = 0.0;
      for (int64_t p = 0; p < np; ++p) {
        const Frame& f = frames[p];
        Vec3 hit;
        double weight = 1.0;
        if (parallel) {
          const Vec3 d = (1.0 / norm(f.src_or_ray)) * f.src_or_ray;
          const double t = dot(f.det - x, f.n_hat) / dot(d, f.n_hat);
          hit = x + t * d;
        } else {
          const double l = dot(x - f.src_or_ray, f.n_hat);
          if (!(l > 0)) continue;
          hit = f.src_or_ray + (f.sd / l) * (x - f.src_or_ray);
          weight = (f.so / l) * (f.so / l);
        }
        const double cu = dot(hit - f.det, f.u_hat) / f.du + 0.5 * (cols - 1);
        const double cv = rows > 1 ? dot(hit - f.det, f.v_hat) / f.dv + 0.5 * (rows - 1) : 0.0;
        const double fu = std::floor(cu), fv = std::floor(cv);
        const int64_t c0 = static_cast<int64_t>(fu), r0 = static_cast<int64_t>(fv);
        const double au = cu - fu, av = cv - fv;
        double value = 0.0;
        for (int dr = 0; dr < (rows > 1 ? 2 : 1); ++dr) {
          const int64_t rr = r0 + dr;
          if (rr < 0 || rr >= rows) continue;
          const double wr = rows > 1 ? (dr ? av : 1 - av) : 1.0;
          for (int dc = 0; dc < 2; ++dc) {
            const int64_t cc = c0 + dc;
            if (cc < 0 || cc >= cols) continue;
            value += wr * (dc ? au : 1 - au) * filtered[(p * rows + rr) * cols + cc];
          }
        }
        sum += weight * value;
      }
      op[idx] = static_cast<float>(scale * sum);
    }
  });
  FbpResult r;
  r.mu = out;
  r.labels = threshold_labels(out, problem.mu_per_mm);
  return r;
}

}  // namespace dxct::recon
