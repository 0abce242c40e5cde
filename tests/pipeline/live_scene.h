// The disc scene of the solver tests, cut into the per-view pieces the live
// pipeline receives: a scan header and one PreparedView per projection.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "pipeline/view_preprocessor.h"
#include "storage/scan_folder.h"
#include "tests/recon/disc_scene.h"

namespace dxct::pipeline::test_scenes {

struct LiveScene {
  recon::test_scenes::DiscScene disc;
  storage::ScanHeader header;
  std::vector<PreparedView> views;
};

// A problem's data as the live pipeline receives it: its scan header (the
// projector's geometry and volume, the materials) and one PreparedView per
// projection.
inline void split_into_views(const recon::Problem& problem, storage::ScanHeader& header,
                             std::vector<PreparedView>& views) {
  const auto& g = problem.projector->geometry();
  header.geometry = g;
  header.volume = problem.projector->volume();
  header.data_kind = "log";
  for (size_t k = 0; k < problem.mu_per_mm.size(); ++k) {
    header.materials.push_back({"m" + std::to_string(k), problem.mu_per_mm[k]});
  }
  const at::Tensor tau = problem.tau.reshape({g.projection_count(), -1}).contiguous();
  for (int64_t j = 0; j < g.projection_count(); ++j) {
    PreparedView v;
    v.index = j;
    v.vector = g.vectors[static_cast<size_t>(j)];
    const float* row = tau[j].data_ptr<float>();
    v.tau.assign(row, row + tau.size(1));
    v.weights.assign(v.tau.size(), 1.0f);
    views.push_back(std::move(v));
  }
}

inline LiveScene make_live_scene(int views, int64_t n) {
  LiveScene s;
  s.disc = recon::test_scenes::make_disc_scene(recon::test_scenes::golden_angles(views), n);
  split_into_views(s.disc.problem, s.header, s.views);
  return s;
}

inline double accuracy(const std::vector<uint8_t>& labels, const at::Tensor& truth) {
  const auto t = truth.accessor<int64_t, 1>();
  int64_t same = 0;
  for (size_t i = 0; i < labels.size(); ++i) same += labels[i] == t[static_cast<int64_t>(i)];
  return static_cast<double>(same) / static_cast<double>(labels.size());
}

}  // namespace dxct::pipeline::test_scenes
