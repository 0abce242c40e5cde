#include "recon/metrics/mcc.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace dxct::recon {

BinaryCounts binary_counts(const std::vector<uint8_t>& predicted, const std::vector<uint8_t>& truth) {
  if (predicted.empty() || predicted.size() != truth.size()) {
    throw std::invalid_argument("binary_counts: predicted has " + std::to_string(predicted.size()) +
                                " labels and truth " + std::to_string(truth.size()) +
                                "; both must be non-empty and the same size");
  }
  BinaryCounts c;
  for (size_t i = 0; i < truth.size(); ++i) {
    const bool p = predicted[i] != 0, t = truth[i] != 0;
    if (p && t) ++c.tp;
    else if (!p && !t) ++c.tn;
    else if (p) ++c.fp;
    else ++c.fn;
  }
  return c;
}

double matthews_correlation(const BinaryCounts& c) {
  const double tp = static_cast<double>(c.tp), tn = static_cast<double>(c.tn);
  const double fp = static_cast<double>(c.fp), fn = static_cast<double>(c.fn);
  const double den = (tp + fp) * (tp + fn) * (tn + fp) * (tn + fn);
  if (!(den > 0)) return 0.0;
  return (tp * tn - fp * fn) / std::sqrt(den);
}

double matthews_correlation(const std::vector<uint8_t>& predicted, const std::vector<uint8_t>& truth) {
  return matthews_correlation(binary_counts(predicted, truth));
}

}  // namespace dxct::recon
