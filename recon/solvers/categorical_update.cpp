#include "recon/solvers/categorical_update.h"

#include <cmath>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/solvers/simplex.h"

namespace dxct::recon {

namespace {

// One voxel row (fixed slice and row, all columns): the loops run along the
// contiguous column index without integer divisions.
template <OptimizerKind Kind>
void update_row(const FusedUpdate& u, int64_t k, int64_t i, double step_size, double sqrt_bias2) {
  const tv::Grid& s = u.grid;
  const int64_t m = s.m, nx = s.nx, plane = s.nx * s.ny;
  const OptimizerSettings& o = u.optimizer;
  const float beta1 = static_cast<float>(o.beta1), beta2 = static_cast<float>(o.beta2);
  const float one_minus_beta1 = 1.0f - beta1, one_minus_beta2 = 1.0f - beta2;
  const float inv_sqrt_bias2 = static_cast<float>(1.0 / sqrt_bias2);
  const float eps = static_cast<float>(o.epsilon), lr = static_cast<float>(o.learning_rate);
  const float mom = static_cast<float>(o.momentum), step = static_cast<float>(step_size);
  const float tvw = static_cast<float>(u.tv_weight);
  float d[64], g[64], next[64];
  const int64_t row0 = (k * s.ny + i) * nx;
  for (int64_t j = 0; j < nx; ++j) {
    const int64_t idx = row0 + j;
    const float* th = u.theta + idx * m;
    const float bi = u.b[idx], ci = u.c[idx], mh = u.mu_hat[idx];
    float dbar = 0.0f, v = 0.0f;
    for (int64_t c = 0; c < m; ++c) {
      d[c] = static_cast<float>(u.mu[c]) - mh;
      dbar += th[c] * d[c];
      v += th[c] * d[c] * d[c];
    }
    const float sc = static_cast<float>(u.scale);
    for (int64_t c = 0; c < m; ++c) g[c] = sc * (2.0f * bi * (d[c] - dbar) + ci * (d[c] * d[c] - v));
    if (u.inv_norm != nullptr) {
      const float own = tvw * static_cast<float>(u.inv_norm[idx]);
      const int64_t fwd[3] = {j + 1 < nx ? idx + 1 : -1, i + 1 < s.ny ? idx + nx : -1,
                              k + 1 < s.nz ? idx + plane : -1};
      const int64_t bwd[3] = {j > 0 ? idx - 1 : -1, i > 0 ? idx - nx : -1, k > 0 ? idx - plane : -1};
      for (int a = 0; a < 3; ++a) {
        if (fwd[a] >= 0) {
          const float* o2 = u.theta + fwd[a] * m;
          for (int64_t c = 0; c < m; ++c) g[c] -= own * (o2[c] - th[c]);
        }
        if (bwd[a] >= 0) {
          const float* p = u.theta + bwd[a] * m;
          const float w = tvw * static_cast<float>(u.inv_norm[bwd[a]]);
          for (int64_t c = 0; c < m; ++c) g[c] += w * (th[c] - p[c]);
        }
      }
    }
    float mean = 0.0f;
    for (int64_t c = 0; c < m; ++c) mean += th[c] * g[c];
    for (int64_t c = 0; c < m; ++c) g[c] = u.natural ? th[c] * (g[c] - mean) : g[c] - mean;
    float* m1 = u.moment1 + idx * m;
    if constexpr (Kind == OptimizerKind::adam) {
      float* m2 = u.moment2 + idx * m;
      for (int64_t c = 0; c < m; ++c) {
        m1[c] = beta1 * m1[c] + one_minus_beta1 * g[c];
        m2[c] = beta2 * m2[c] + one_minus_beta2 * g[c] * g[c];
        next[c] = th[c] - step * m1[c] / (std::sqrt(m2[c]) * inv_sqrt_bias2 + eps);
      }
    } else if constexpr (Kind == OptimizerKind::momentum) {
      for (int64_t c = 0; c < m; ++c) {
        m1[c] = mom * m1[c] + g[c];
        next[c] = th[c] - lr * m1[c];
      }
    } else {
      for (int64_t c = 0; c < m; ++c) next[c] = th[c] - lr * g[c];
    }
    project_row_to_simplex(next, m);
    float expectation = 0.0f;
    float* out = u.theta_next + idx * m;
    for (int64_t c = 0; c < m; ++c) {
      out[c] = next[c];
      expectation += next[c] * static_cast<float>(u.mu[c]);
    }
    if (u.mu_hat_next != nullptr) u.mu_hat_next[idx] = expectation;
  }
}

template <OptimizerKind Kind>
void update_all(const FusedUpdate& u, double step_size, double sqrt_bias2) {
  const int64_t rows = u.grid.nz * u.grid.ny;
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, rows, 4), [&](const tbb::blocked_range<int64_t>& r) {
    for (int64_t row = r.begin(); row != r.end(); ++row) {
      update_row<Kind>(u, row / u.grid.ny, row % u.grid.ny, step_size, sqrt_bias2);
    }
  });
}

}  // namespace

void fused_categorical_update(const FusedUpdate& u) {
  const OptimizerSettings& o = u.optimizer;
  const double bias1 = 1.0 - std::pow(o.beta1, static_cast<double>(u.step));
  const double bias2 = 1.0 - std::pow(o.beta2, static_cast<double>(u.step));
  switch (o.kind) {
    case OptimizerKind::adam:
      update_all<OptimizerKind::adam>(u, o.learning_rate / bias1, std::sqrt(bias2));
      break;
    case OptimizerKind::momentum:
      update_all<OptimizerKind::momentum>(u, 0.0, 1.0);
      break;
    case OptimizerKind::sgd:
      update_all<OptimizerKind::sgd>(u, 0.0, 1.0);
      break;
  }
}

}  // namespace dxct::recon
