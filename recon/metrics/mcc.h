// Matthews correlation coefficient of a binary segmentation, the HTC2022
// challenge's score (no libtorch here):
//   MCC = (TP TN - FP FN) / sqrt((TP + FP)(TP + FN)(TN + FP)(TN + FN)),
// with "positive" = label != 0 (the object material). 0 when a factor of
// the denominator is 0 (a constant image), as the challenge's scoring did.
// Tests: tests/recon/test_mcc.cpp.
#pragma once

#include <cstdint>
#include <vector>

namespace dxct::recon {

struct BinaryCounts {
  int64_t tp = 0, tn = 0, fp = 0, fn = 0;
};

// Throws std::invalid_argument when the sizes differ or are zero.
BinaryCounts binary_counts(const std::vector<uint8_t>& predicted, const std::vector<uint8_t>& truth);
double matthews_correlation(const BinaryCounts& counts);
double matthews_correlation(const std::vector<uint8_t>& predicted, const std::vector<uint8_t>& truth);

}  // namespace dxct::recon
