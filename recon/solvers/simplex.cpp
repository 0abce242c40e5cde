#include "recon/solvers/simplex.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <stdexcept>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace dxct::recon {

namespace {

template <class T>
void project_row(T* row, int64_t m) {
  constexpr int64_t kMaxStack = 64;
  T sorted[kMaxStack];
  bool finite = true;
  for (int64_t k = 0; k < m; ++k) {
    finite = finite && std::isfinite(row[k]);
    sorted[k] = row[k];
  }
  if (!finite) {
    for (int64_t k = 0; k < m; ++k) row[k] = T(1) / static_cast<T>(m);
    return;
  }
  std::sort(sorted, sorted + m, std::greater<T>());
  double cumulative = 0.0, shift = 0.0;
  for (int64_t k = 0; k < m; ++k) {
    cumulative += sorted[k];
    const double candidate = (cumulative - 1.0) / static_cast<double>(k + 1);
    if (sorted[k] - candidate > 0) shift = candidate;
  }
  for (int64_t k = 0; k < m; ++k) {
    row[k] = static_cast<T>(std::max(0.0, static_cast<double>(row[k]) - shift));
  }
}

}  // namespace

void project_rows_to_simplex_(at::Tensor& theta) {
  if (theta.dim() != 2 || !theta.is_contiguous() || theta.is_cuda()) {
    throw std::invalid_argument("simplex projection needs a contiguous CPU [N, m] tensor");
  }
  const int64_t n = theta.size(0), m = theta.size(1);
  if (m > 64) throw std::invalid_argument("at most 64 materials");
  AT_DISPATCH_FLOATING_TYPES(theta.scalar_type(), "project_rows_to_simplex", [&] {
    scalar_t* data = theta.data_ptr<scalar_t>();
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, 2048),
                      [&](const tbb::blocked_range<int64_t>& range) {
                        for (int64_t i = range.begin(); i != range.end(); ++i) {
                          project_row(data + i * m, m);
                        }
                      });
  });
}

}  // namespace dxct::recon
