#include "recon/priors/disc_support.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

namespace dxct::recon {

namespace {

struct Edge {
  double nx, ny, d;  // n . c + R = d, n the outward unit normal
};

// Solve the 3 x 3 normal equations of the edges with use[i].
bool solve(const std::vector<Edge>& edges, const std::vector<bool>& use, std::array<double, 3>& x) {
  double a[3][3] = {}, b[3] = {};
  for (size_t i = 0; i < edges.size(); ++i) {
    if (!use[i]) continue;
    const double row[3] = {edges[i].nx, edges[i].ny, 1.0};
    for (int r = 0; r < 3; ++r) {
      b[r] += row[r] * edges[i].d;
      for (int c = 0; c < 3; ++c) a[r][c] += row[r] * row[c];
    }
  }
  for (int c = 0; c < 3; ++c) {
    int piv = c;
    for (int r = c + 1; r < 3; ++r) {
      if (std::abs(a[r][c]) > std::abs(a[piv][c])) piv = r;
    }
    if (!(std::abs(a[piv][c]) > 1e-12)) return false;
    for (int k = 0; k < 3; ++k) std::swap(a[c][k], a[piv][k]);
    std::swap(b[c], b[piv]);
    for (int r = c + 1; r < 3; ++r) {
      const double f = a[r][c] / a[c][c];
      for (int k = c; k < 3; ++k) a[r][k] -= f * a[c][k];
      b[r] -= f * b[c];
    }
  }
  for (int r = 2; r >= 0; --r) {
    double s = b[r];
    for (int k = r + 1; k < 3; ++k) s -= a[r][k] * x[k];
    x[r] = s / a[r][r];
  }
  return true;
}

}  // namespace

DiscFit fit_disc_support(const ProjectionGeometry& g, const std::vector<float>& tau,
                         const DiscFitOptions& o) {
  if (!is_2d(g.type)) throw std::invalid_argument("the disc support needs a 2D geometry");
  const int64_t cols = g.cols;
  if (static_cast<int64_t>(tau.size()) != g.projection_count() * cols) {
    throw std::invalid_argument("the disc support needs " + std::to_string(g.projection_count() * cols) +
                                " optical depths, found " + std::to_string(tau.size()));
  }
  const bool parallel = is_parallel(g.type);
  std::vector<Edge> edges;
  for (int64_t p = 0; p < g.projection_count(); ++p) {
    const float* t = tau.data() + p * cols;
    int64_t first = -1, last = -1;
    for (int64_t j = 0; j < cols; ++j) {
      if (t[j] > o.edge_tau) {
        if (first < 0) first = j;
        last = j;
      }
    }
    if (first <= 0 || last < 0 || last >= cols - 1) continue;  // no object, or truncated
    const auto& v = g.vectors[p];
    const double ux = v[6], uy = v[7];
    auto point = [&](double j) {
      const double s = j - (cols - 1) / 2.0;
      return std::array<double, 2>{v[3] + s * ux, v[4] + s * uy};
    };
    // Sub-pixel tangent: near a disc's edge the chord grows as sqrt(h) with
    // the distance h from the tangent, so tau^2 is linear in h; extrapolate
    // tau^2 from the two outermost object pixels to 0 (at most one pixel out).
    auto tangent = [&](int64_t j_edge, int64_t step_in) {
      const double a = static_cast<double>(t[j_edge]) * t[j_edge];
      const double b = static_cast<double>(t[j_edge + step_in]) * t[j_edge + step_in];
      const double f = (b > a) ? std::clamp(a / (b - a), 0.0, 1.0) : 0.5;
      return static_cast<double>(j_edge) - f * static_cast<double>(step_in);
    };
    for (int side = 0; side < 2; ++side) {
      const double j = side == 0 ? tangent(first, 1) : tangent(last, -1);
      const auto q = point(j);
      double dx, dy, sx, sy;
      if (parallel) {
        dx = v[0];
        dy = v[1];
        sx = q[0];
        sy = q[1];
      } else {
        dx = q[0] - v[0];
        dy = q[1] - v[1];
        sx = v[0];
        sy = v[1];
      }
      const double len = std::hypot(dx, dy);
      if (!(len > 0)) continue;
      double nx = -dy / len, ny = dx / len;
      // Outward: towards -u on the first edge, +u on the last.
      const double along_u = nx * ux + ny * uy;
      if ((side == 0) == (along_u > 0)) {
        nx = -nx;
        ny = -ny;
      }
      edges.push_back({nx, ny, nx * sx + ny * sy});
    }
  }
  if (edges.size() < 3) {
    throw std::invalid_argument("the disc support found " + std::to_string(edges.size()) +
                                " object edges in the projections; it needs at least 3 (is edge_tau "
                                "above the object's optical depth?)");
  }
  std::vector<bool> use(edges.size(), true);
  std::array<double, 3> x{0, 0, 0};
  std::vector<double> res(edges.size());
  for (int round = 0;; ++round) {
    if (!solve(edges, use, x)) throw std::invalid_argument("the disc support fit is singular");
    std::vector<double> used_res;
    for (size_t i = 0; i < edges.size(); ++i) {
      res[i] = std::abs(edges[i].nx * x[0] + edges[i].ny * x[1] + x[2] - edges[i].d);
      if (use[i]) used_res.push_back(res[i]);
    }
    if (round >= o.rounds) break;
    std::nth_element(used_res.begin(), used_res.begin() + used_res.size() / 2, used_res.end());
    const double cut = std::max(3.0 * used_res[used_res.size() / 2], o.min_outlier_mm);
    size_t kept = 0;
    for (size_t i = 0; i < edges.size(); ++i) kept += res[i] <= cut;
    if (kept < 3) break;
    for (size_t i = 0; i < edges.size(); ++i) use[i] = res[i] <= cut;
  }
  DiscFit fit;
  fit.cx_mm = x[0];
  fit.cy_mm = x[1];
  fit.radius_mm = x[2];
  double ss = 0;
  for (size_t i = 0; i < edges.size(); ++i) {
    if (use[i]) {
      ss += res[i] * res[i];
      ++fit.edges;
    }
  }
  fit.rms_mm = fit.edges ? std::sqrt(ss / fit.edges) : 0.0;
  return fit;
}

std::vector<uint8_t> disc_mask(const VolumeGeometry& v, const DiscFit& disc, double margin_mm) {
  if (!v.is_2d()) throw std::invalid_argument("disc_mask needs a 2D volume");
  std::vector<uint8_t> mask(v.ny * v.nx, 0);
  const double r = disc.radius_mm + margin_mm;
  for (int64_t i = 0; i < v.ny; ++i) {
    const double y = ((v.ny - 1) / 2.0 - i) * v.vy_mm;
    for (int64_t j = 0; j < v.nx; ++j) {
      const double x = (j - (v.nx - 1) / 2.0) * v.vx_mm;
      mask[i * v.nx + j] = std::hypot(x - disc.cx_mm, y - disc.cy_mm) <= r ? 1 : 0;
    }
  }
  return mask;
}

}  // namespace dxct::recon
