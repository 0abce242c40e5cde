// A parallel sum that repeats to the last bit: the range is cut into chunks
// of `grain` and the partial sums joined in one fixed order, whatever the
// number of threads and the machine's load. Losses that a line search or a
// report follows are summed with it (tbb::parallel_reduce joins in the order
// the threads finish, which moved a TVR-DART result with the machine's load).
#pragma once

#include <cstdint>

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

namespace dxct::recon {

// The sum of part(first, last) over chunks [first, last) of [0, n).
template <class Part>
double deterministic_sum(int64_t n, int64_t grain, const Part& part) {
  return tbb::parallel_deterministic_reduce(
      tbb::blocked_range<int64_t>(0, n, grain), 0.0,
      [&](const tbb::blocked_range<int64_t>& r, double acc) { return acc + part(r.begin(), r.end()); },
      [](double a, double b) { return a + b; });
}

}  // namespace dxct::recon
