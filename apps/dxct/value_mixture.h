// A 1D Gaussian mixture fitted to pixel values (OpenCV's EM, k-means
// start): the classes of a dense reconstruction, for calibrating materials
// without a segmentation (dxct calibrate-image, docs/gel_phantom.md).
// Tests: tests/apps/test_value_mixture.cpp.
#pragma once

#include <vector>

namespace dxct::apps {

struct MixtureComponent {
  double mean = 0.0, sd = 0.0, weight = 0.0;
};

struct ValueMixture {
  std::vector<MixtureComponent> components;  // sorted by mean
  double log_likelihood = 0.0;               // total over the values
  double bic = 0.0;                          // -2 logL + (3k - 1) ln n
};

// Throws std::invalid_argument when k < 1 or there are fewer than 10 k
// values; std::runtime_error when EM fails.
ValueMixture fit_value_mixture(const std::vector<float>& values, int k);

}  // namespace dxct::apps
