// The simulated scenes of `dxct bench` (paper section 4, Fig. 7), built in
// memory: a phantom from acquisition/simulation, its projections through the
// same projector the methods use, Poisson noise where the scenario asks.
//
//   full360     golden-ratio angles over 360 degrees
//   limited120  uniform angles over 120 degrees
//   limited90   uniform angles over 90 degrees
//   poisson     golden-ratio angles over 360 degrees, 5e4 photons per pixel
//
// 2D: parallel beam, materials evenly spaced in [0, 0.04] 1/mm, a detector
// twice as wide (in pixels) as the grid. 3D: cone beam (source at 4, detector
// at 2 grid widths), a detector 1.5x the grid, coarser features (small grids).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <ATen/Tensor.h>

#include "preprocessing/flat_field.h"
#include "recon/projector/projector.h"
#include "recon/solvers/problem.h"

namespace dxct::apps {

struct BenchScene {
  std::string scenario;  // full360, limited120, limited90, poisson
  int dims = 2;
  int64_t size = 128;
  int materials = 6;
  int n_proj = 30;
  uint64_t seed = 101;
  double feature_scale = 1.0;
  std::string projector = "auto";
  // The poisson scenario's weights (a config's preprocessing.weights), set by
  // the correction of its counts as a scan's would be (zero counts get weight
  // 0). The noise-free scenarios' exact depths have no photon statistics to
  // weight by: their weights are 1.
  preprocessing::RayWeights ray_weights = preprocessing::RayWeights::uniform;
};

struct BuiltScene {
  std::unique_ptr<recon::Projector> projector;
  recon::Problem problem;  // prepared
  std::vector<uint8_t> truth;
};

std::vector<std::string> bench_scenarios();
// Throws std::invalid_argument "unknown <what> '<name>'; use ..." unless name
// is one of bench_scenarios(); what names the option it came from.
void check_bench_scenario(const std::string& name, const std::string& what);
// The bench's materials per phantom: 6 in 2D, 7 in 3D (paper section 4).
int bench_materials(int dims);
// The 3D phantoms' feature scale of the full bench (48^3) and of --quick's
// (24^3): coarser features on small grids.
constexpr double kBenchFeatureScale3d = 2.67;
constexpr double kQuickBenchFeatureScale3d = 4.0;
// Throws std::invalid_argument naming the scenario or size that is wrong.
BuiltScene build_bench_scene(const BenchScene& scene);

// "full360-2d", "limited90-3d", ...
std::string scenario_label(const std::string& scenario, int dims);

}  // namespace dxct::apps
