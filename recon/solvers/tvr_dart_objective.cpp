#include "recon/solvers/tvr_dart_objective.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "recon/solvers/deterministic_sum.h"
#include "recon/solvers/total_variation_kernel.h"

namespace dxct::recon {

namespace {

constexpr double kMinGap = 1e-3;  // smallest gray-level gap, units of dmu
constexpr int64_t kGrain = 1024;


}  // namespace

at::Tensor soft_segmentation(const at::Tensor& u, const at::Tensor& gamma, double k) {
  const int64_t m = gamma.size(0);
  const at::Tensor lower = gamma.slice(0, 0, m - 1), upper = gamma.slice(0, 1, m);
  const at::Tensor gaps = (upper - lower).clamp_min(kMinGap).reshape({1, m - 1});
  const at::Tensor th = (0.5 * (lower + upper)).reshape({1, m - 1});
  const at::Tensor steps = gaps * at::sigmoid((2.0 * k) / gaps * (u.reshape({-1, 1}) - th));
  return gamma.slice(0, 0, 1) + steps.sum(1);
}

at::Tensor tvr_dart_objective(const baselines::DataTerm& d, const at::Tensor& u,
                              const at::Tensor& gray_levels, const TvrDartTerms& t) {
  const at::Tensor s = soft_segmentation(u, gray_levels, t.sharpness);
  at::Tensor loss = baselines::data_loss(d, d.mu_min + d.mu_range * s);
  if (t.tv_weight > 0) {
    loss = loss + t.tv_weight * baselines::huber_tv(s, d.problem.projector->volume(), t.huber_epsilon);
  }
  return loss;
}

double tvr_dart_value_and_gradient(const baselines::DataTerm& d, const at::Tensor& u_in,
                                   const at::Tensor& gray_levels, const TvrDartTerms& t,
                                   at::Tensor& gradient) {
  const Projector& a = *d.problem.projector;
  const VolumeGeometry& v = a.volume();
  const int64_t n = v.voxel_count();
  const at::Tensor u = u_in.detach().reshape({-1}).to(at::kFloat).contiguous();
  if (u.size(0) != n || d.problem.tau.is_cuda() || u.is_cuda() || !gradient.is_contiguous() ||
      gradient.numel() != n || gradient.scalar_type() != at::kFloat || gradient.is_cuda()) {
    throw std::invalid_argument(
        "tvr_dart_value_and_gradient needs CPU float32 u and gradient with one value per voxel");
  }
  // The steps of S: offsets t_j, slopes 2K / gap_j, heights gap_j.
  const at::Tensor g = gray_levels.detach().to(at::kDouble).contiguous();
  const int64_t m = g.size(0);
  const double* gp = g.data_ptr<double>();
  std::vector<float> mid, slope, height;
  for (int64_t j = 0; j + 1 < m; ++j) {
    const double gap = std::max(gp[j + 1] - gp[j], kMinGap);
    mid.push_back(static_cast<float>(0.5 * (gp[j] + gp[j + 1])));
    slope.push_back(static_cast<float>(2.0 * t.sharpness / gap));
    height.push_back(static_cast<float>(gap));
  }
  const float base = static_cast<float>(gp[0]);

  // S(u), S'(u) and x = mu_min + dmu S.
  std::vector<float> s(static_cast<size_t>(n)), ds(static_cast<size_t>(n));
  at::Tensor x = at::empty({n}, at::kFloat);
  const float* up = u.data_ptr<float>();
  float* xp = x.data_ptr<float>();
  const float mu_min = static_cast<float>(d.mu_min), dmu = static_cast<float>(d.mu_range);
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, kGrain), [&](const tbb::blocked_range<int64_t>& r) {
    for (int64_t i = r.begin(); i != r.end(); ++i) {
      float value = base, slope_sum = 0.0f;
      for (size_t j = 0; j < mid.size(); ++j) {
        const float sig = 1.0f / (1.0f + std::exp(-slope[j] * (up[i] - mid[j])));
        value += height[j] * sig;
        slope_sum += height[j] * slope[j] * sig * (1.0f - sig);
      }
      s[i] = value;
      ds[i] = slope_sum;
      xp[i] = mu_min + dmu * value;
    }
  });

  // Data term: e = A x - tau, value s sum w e^2, back projection of w e.
  at::Tensor we = a.forward(x).reshape({-1}).contiguous();
  const float* tau = d.problem.tau.data_ptr<float>();
  const float* w = d.problem.weights.data_ptr<float>();
  float* wep = we.data_ptr<float>();
  const double data = d.scale * deterministic_sum(we.numel(), kGrain, [&](int64_t first, int64_t last) {
    double acc = 0.0;
    for (int64_t r = first; r != last; ++r) {
      const float e = wep[r] - tau[r];
      wep[r] = w[r] * e;
      acc += static_cast<double>(wep[r]) * e;
    }
    return acc;
  });
  const at::Tensor back = a.back(we).reshape({-1}).contiguous();
  const float* bp = back.data_ptr<float>();

  // Huber TV of S: per voxel h(|grad S|), and 2 dh/d|grad S|^2 = 1 / max(|grad S|, eps).
  const tv::Grid grid{v.nz, v.ny, v.nx, 1};
  const double eps = t.huber_epsilon;
  std::vector<double> inv(static_cast<size_t>(n));
  double tv_value = 0.0;
  if (t.tv_weight > 0) {
    tv_value = deterministic_sum(n, kGrain, [&](int64_t first, int64_t last) {
      double acc = 0.0;
      for (int64_t i = first; i != last; ++i) {
        const tv::Neighbours nb = tv::neighbours(grid, i);
        double sq = 0.0;
        for (int64_t f : nb.fwd) {
          if (f >= 0) sq += (static_cast<double>(s[f]) - s[i]) * (static_cast<double>(s[f]) - s[i]);
        }
        if (sq <= eps * eps) {
          acc += sq / (2.0 * eps);
          inv[i] = 1.0 / eps;
        } else {
          const double norm = std::sqrt(sq);
          acc += norm - 0.5 * eps;
          inv[i] = 1.0 / norm;
        }
      }
      return acc;
    });
  }

  const double data_factor = 2.0 * d.scale * d.mu_range;
  float* gout = gradient.data_ptr<float>();
  tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, kGrain), [&](const tbb::blocked_range<int64_t>& r) {
    for (int64_t i = r.begin(); i != r.end(); ++i) {
      double dfds = data_factor * bp[i];
      if (t.tv_weight > 0) tv::add_gradient_row(s.data(), grid, inv.data(), i, t.tv_weight, &dfds);
      gout[i] = static_cast<float>(ds[i] * dfds);
    }
  });
  return data + t.tv_weight * tv_value;
}

}  // namespace dxct::recon
