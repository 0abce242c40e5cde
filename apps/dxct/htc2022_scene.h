// The HTC2022 scene: what a scene config (configs/htc2022.json) states about
// the challenge's acrylic discs, and one reconstruction of a (subsampled)
// challenge sinogram with it. Used by dxct bench-htc2022.
//
// {
//   "recon": { ... },              a reconstruct --config (recon_config.h);
//                                  keys left out: configs/default.json's
//   "support": { "enabled": true,  fit the disc outline to the data and fix
//                "edge_tau": 0.05, the voxels outside it (plus margin_mm)
//                "margin_mm": 0.5,   to air (recon/priors/disc_support.h);
//                "rim_mm": 2.0 }   a solid rim: the categorical solver
//                                  fixes the voxels within rim_mm inside
//                                  the outline to acrylic (0: no rim)
//   "beam_hardening": true,        linearize tau with the materials file's
//                                  polynomial (preprocessing/beam_hardening.h)
//   "init": "sirt" | "support"     categorical start: SIRT's or TVR-DART's
//           | "tvr-dart",          soft assignment (recon/solvers/
//   "init_fill": 0.5               categorical_solver.h), or theta(last
//                                  material) = init_fill inside the
//                                  support, air outside
// }
// Every key is optional; unknown keys are refused.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "apps/dxct/recon_config.h"
#include "recon/priors/disc_support.h"
#include "storage/import/htc2022_import.h"

namespace dxct::apps {

// The categorical settings for this scene (the rest as configs/default.json).
ReconConfig htc2022_recon_defaults();

// The built-in scene equals configs/htc2022.json (a test checks).
struct Htc2022Scene {
  ReconConfig recon = htc2022_recon_defaults();
  bool support = true;
  recon::DiscFitOptions disc;
  double support_margin_mm = 0.0;
  // A solid rim: the categorical solver fixes the voxels within rim_mm inside
  // the fitted outline (out to its margin) to the last (densest) material;
  // 0: off.
  double support_rim_mm = 2.0;
  bool beam_hardening = true;
  std::string init = "support";  // or "sirt"
  double init_fill = 0.9;
};

Htc2022Scene parse_htc2022_scene(const nlohmann::json& json);
Htc2022Scene load_htc2022_scene(const std::filesystem::path& path);
nlohmann::json to_json(const Htc2022Scene& scene);

struct Htc2022Run {
  std::vector<uint8_t> labels;  // [ny][nx]
  recon::VolumeGeometry volume;  // the grid of labels (the official segmentations')
  double seconds = 0.0;         // reconstruction (setup included)
  int iterations = 0;
  std::optional<recon::DiscFit> disc;
  double mean_confidence = 0.0;  // categorical only
  std::optional<recon::StartReport> start;  // categorical only
};

// Reconstructs the projections `indices` of `data` on a volume_size^2 grid
// with `method` (categorical, sirt, dart or fbp).
Htc2022Run reconstruct_htc2022(const storage::Htc2022Sinogram& data, const std::vector<int64_t>& indices,
                               const storage::MaterialFile& materials, const Htc2022Scene& scene,
                               const std::string& method, int64_t volume_size);

// The projections whose angle lies in [start_deg, start_deg + arc_deg]
// (1e-6 degree tolerance), in file order.
std::vector<int64_t> arc_indices(const std::vector<double>& angles_deg, double start_deg, double arc_deg);

}  // namespace dxct::apps
