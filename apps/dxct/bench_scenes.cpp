#include "apps/dxct/bench_scenes.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include <ATen/ATen.h>

#include "acquisition/simulation/angles.h"
#include "acquisition/simulation/phantom.h"
#include "preprocessing/flat_field.h"

namespace dxct::apps {

namespace {

constexpr double kMuMax = 0.04;        // 1/mm
constexpr double kPoissonPhotons = 5e4;  // per detector pixel, paper section 4

}  // namespace

std::vector<std::string> bench_scenarios() { return {"full360", "limited120", "limited90", "poisson"}; }

void check_bench_scenario(const std::string& name, const std::string& what) {
  const std::vector<std::string> known = bench_scenarios();
  if (std::find(known.begin(), known.end(), name) == known.end()) {
    throw std::invalid_argument("unknown " + what + " '" + name + "'; use full360, limited120, limited90 or poisson");
  }
}

int bench_materials(int dims) { return dims == 3 ? 7 : 6; }

std::string scenario_label(const std::string& scenario, int dims) {
  return scenario + (dims == 3 ? "-3d" : "-2d");
}

BuiltScene build_bench_scene(const BenchScene& s) {
  if (s.dims != 2 && s.dims != 3) throw std::invalid_argument("bench dims must be 2 or 3");
  if (s.n_proj < 1) throw std::invalid_argument("bench projection counts must be >= 1");
  check_bench_scenario(s.scenario, "bench scenario");
  std::vector<double> angles;
  if (s.scenario == "full360" || s.scenario == "poisson") {
    angles = acquisition::golden_ratio_angles(s.n_proj);
  } else if (s.scenario == "limited120") {
    angles = acquisition::uniform_arc_angles(s.n_proj, 120.0 * M_PI / 180.0);
  } else {  // limited90
    angles = acquisition::uniform_arc_angles(s.n_proj, 90.0 * M_PI / 180.0);
  }
  acquisition::PhantomOptions po;
  po.size = s.size;
  po.materials = s.materials;
  po.seed = s.seed;
  po.feature_scale = s.feature_scale;
  BuiltScene out;
  out.truth = s.dims == 2 ? acquisition::make_phantom_2d(po) : acquisition::make_phantom_3d(po);

  recon::CircularGeometry cg;
  cg.angles_rad = angles;
  recon::VolumeGeometry v;
  v.nx = v.ny = s.size;
  if (s.dims == 2) {
    cg.type = recon::GeometryType::parallel2d;
    cg.cols = 2 * s.size;
    cg.spacing_u_mm = 1.0;
  } else {
    v.nz = s.size;
    cg.type = recon::GeometryType::cone3d;
    cg.cols = cg.rows = (3 * s.size + 1) / 2;
    cg.source_origin_mm = 4.0 * static_cast<double>(s.size);
    cg.origin_detector_mm = 2.0 * static_cast<double>(s.size);
    cg.spacing_u_mm = cg.spacing_v_mm = (cg.source_origin_mm + cg.origin_detector_mm) / cg.source_origin_mm;
  }
  recon::ProjectorOptions opt;
  opt.kind = recon::parse_projector_kind(s.projector);
  out.projector = recon::make_projector(recon::expand(cg), v, opt);

  std::vector<double> mu;
  for (int k = 0; k < s.materials; ++k) mu.push_back(kMuMax * k / (s.materials - 1));
  std::vector<float> mu_f(mu.begin(), mu.end());
  std::vector<int64_t> labels(out.truth.begin(), out.truth.end());
  const at::Tensor x = at::tensor(mu_f).index_select(0, at::tensor(labels));
  at::Tensor tau = out.projector->forward(x).reshape({-1}).contiguous();
  at::Tensor weights = at::ones_like(tau);
  if (s.scenario == "poisson") {
    std::mt19937_64 rng(s.seed * 7919 + static_cast<uint64_t>(s.n_proj));
    const int64_t n = tau.numel();
    std::vector<float> counts(static_cast<size_t>(n)), dark(static_cast<size_t>(n), 0.0f),
        flat(static_cast<size_t>(n), static_cast<float>(kPoissonPhotons));
    const float* t = tau.data_ptr<float>();
    for (int64_t r = 0; r < n; ++r) {
      std::poisson_distribution<int64_t> poisson(kPoissonPhotons * std::exp(-static_cast<double>(t[r])));
      counts[static_cast<size_t>(r)] = static_cast<float>(poisson(rng));
    }
    // The same correction as measured data: zero counts get weight 0.
    preprocessing::CorrectionOptions options;
    options.ray_weights = s.ray_weights;
    preprocessing::correct_intensity(counts.data(), dark.data(), flat.data(), static_cast<size_t>(n),
                                     tau.data_ptr<float>(), weights.data_ptr<float>(), options);
  }
  out.problem.projector = out.projector.get();
  out.problem.tau = tau;
  out.problem.weights = weights;
  out.problem.mu_per_mm = mu;
  out.problem = recon::prepared(out.problem);
  return out;
}

}  // namespace dxct::apps
