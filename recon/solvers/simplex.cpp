#include "recon/solvers/simplex.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <ATen/ATen.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace dxct::recon {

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
                          project_row_to_simplex(data + i * m, m);
                        }
                      });
  });
}

}  // namespace dxct::recon
