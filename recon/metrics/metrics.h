// Segmentation quality against ground truth labels (no libtorch here).
//   accuracy: fraction of voxels whose label equals the truth.
//   mean_iou: mean over the classes present in truth or prediction of
//             |pred = k and truth = k| / |pred = k or truth = k|.
//   rnmp:     relative number of misclassified pixels: misclassified voxels
//             divided by the voxels whose true label is not 0 (the object),
//             or by all voxels when the truth has no object.
#pragma once

#include <cstdint>
#include <vector>

namespace dxct::recon {

struct SegmentationScores {
  double accuracy = 0.0;
  double mean_iou = 0.0;
  double rnmp = 0.0;
  std::vector<double> iou_per_class;  // index = label; NaN when absent in both
};

// Throws std::invalid_argument when sizes differ or are zero.
SegmentationScores score_segmentation(const std::vector<uint8_t>& predicted,
                                      const std::vector<uint8_t>& truth,
                                      int material_count);

}  // namespace dxct::recon
