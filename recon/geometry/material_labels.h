// Hard labels from attenuation values: each value takes the material whose
// mu is nearest (thresholds at the midpoints between the coefficients in
// increasing order; a value at a midpoint takes the upper material). Used by
// the solvers' thresholding (recon::threshold_labels) and the importers'
// reference segmentation. Tests: tests/recon/test_categorical_solver.cpp
// (Thresholding), tests/storage/test_nexus_import.cpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace dxct::recon {

// labels[i] for values[i], i < n: the index in mu_per_mm (which may list the
// materials in any order) of the nearest coefficient. Instantiated for float
// and double.
template <class T>
void labels_at_midpoints(const T* values, size_t n, const std::vector<double>& mu_per_mm, uint8_t* labels);

}  // namespace dxct::recon
