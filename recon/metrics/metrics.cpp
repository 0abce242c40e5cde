#include "recon/metrics/metrics.h"

#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace dxct::recon {

namespace {

void check_labels(const std::vector<uint8_t>& labels, const char* which,
                  int material_count) {
  for (size_t k = 0; k < labels.size(); ++k) {
    if (labels[k] >= material_count) {
      std::ostringstream msg;
      msg << "score_segmentation: " << which << " label "
          << static_cast<int>(labels[k]) << " at index " << k
          << " is outside 0.." << material_count - 1
          << "; pass material_count > " << static_cast<int>(labels[k])
          << " or fix the labels";
      throw std::invalid_argument(msg.str());
    }
  }
}

}  // namespace

SegmentationScores score_segmentation(const std::vector<uint8_t>& predicted,
                                      const std::vector<uint8_t>& truth,
                                      int material_count) {
  if (predicted.empty() || truth.empty() || predicted.size() != truth.size()) {
    std::ostringstream msg;
    msg << "score_segmentation: predicted has " << predicted.size()
        << " labels and truth " << truth.size()
        << "; both must be non-empty and the same size";
    throw std::invalid_argument(msg.str());
  }
  if (material_count < 1 || material_count > 256) {
    std::ostringstream msg;
    msg << "score_segmentation: material_count " << material_count
        << " is outside 1..256";
    throw std::invalid_argument(msg.str());
  }
  check_labels(predicted, "predicted", material_count);
  check_labels(truth, "truth", material_count);

  const auto m = static_cast<size_t>(material_count);
  std::vector<int64_t> intersection(m, 0), pred_count(m, 0), true_count(m, 0);
  int64_t correct = 0, object = 0;
  for (size_t k = 0; k < truth.size(); ++k) {
    const uint8_t p = predicted[k], t = truth[k];
    ++pred_count[p];
    ++true_count[t];
    if (p == t) {
      ++correct;
      ++intersection[t];
    }
    if (t != 0) ++object;
  }

  SegmentationScores scores;
  const auto total = static_cast<double>(truth.size());
  const auto wrong =
      static_cast<double>(static_cast<int64_t>(truth.size()) - correct);
  scores.accuracy = static_cast<double>(correct) / total;
  scores.rnmp = wrong / (object > 0 ? static_cast<double>(object) : total);
  scores.iou_per_class.assign(m, std::numeric_limits<double>::quiet_NaN());
  double iou_sum = 0.0;
  int present = 0;
  for (size_t c = 0; c < m; ++c) {
    const int64_t uni = pred_count[c] + true_count[c] - intersection[c];
    if (uni == 0) continue;
    scores.iou_per_class[c] =
        static_cast<double>(intersection[c]) / static_cast<double>(uni);
    iou_sum += scores.iou_per_class[c];
    ++present;
  }
  scores.mean_iou = iou_sum / present;  // present >= 1: truth is non-empty
  return scores;
}

}  // namespace dxct::recon
