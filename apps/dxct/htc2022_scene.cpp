#include "apps/dxct/htc2022_scene.h"

#include <chrono>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/methods.h"
#include "preprocessing/beam_hardening.h"
#include "preprocessing/flat_field.h"
#include "recon/geometry/label_grid.h"
#include "recon/projector/masked_projector.h"
#include "recon/projector/projector.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/dart_solver.h"
#include "recon/solvers/fbp_solver.h"
#include "recon/solvers/sirt_solver.h"

namespace dxct::apps {

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

template <class T>
void read_key(const json& object, const char* where, const char* key, T& out) {
  if (!object.contains(key)) return;
  try {
    out = object.at(key).get<T>();
  } catch (const json::exception&) {
    throw std::invalid_argument(std::string("scene key '") + where + key + "' has the wrong type");
  }
}

void refuse_unknown(const json& object, const char* where, std::initializer_list<const char*> allowed) {
  for (const auto& item : object.items()) {
    bool ok = false;
    std::string list;
    for (const char* a : allowed) {
      ok = ok || item.key() == a;
      list += (list.empty() ? "" : ", ") + std::string(a);
    }
    if (!ok) {
      throw std::invalid_argument(std::string("unknown scene key '") + where + item.key() +
                                  "'; allowed keys: " + list);
    }
  }
}

// The solver's fixed labels for a solid rim: the last material on the
// support's voxels that lie outside the outline shrunk by rim_mm, -1 (free)
// elsewhere (outside the support the masked projector already ignores them).
at::Tensor rim_labels(const recon::VolumeGeometry& volume, const recon::DiscFit& disc, double rim_mm,
                      const std::vector<uint8_t>& support, int materials) {
  const std::vector<uint8_t> inner = recon::disc_mask(volume, disc, -rim_mm);
  at::Tensor out = at::full({static_cast<int64_t>(support.size())}, -1, at::kLong);
  int64_t* o = out.data_ptr<int64_t>();
  for (size_t i = 0; i < support.size(); ++i) {
    if (support[i] && !inner[i]) o[i] = materials - 1;
  }
  return out;
}

}  // namespace

ReconConfig htc2022_recon_defaults() {
  ReconConfig c;
  c.categorical.iterations = 300;
  c.categorical.tv_weight = 4.0;
  c.categorical.tv_epsilon = 0.02;
  c.categorical.learning_rate = 0.2;
  c.grid_refinement = 1;  // the scan's grid unless the scene names a factor
  return c;
}

Htc2022Scene parse_htc2022_scene(const json& j) {
  if (!j.is_object()) throw std::invalid_argument("the scene config must be a JSON object");
  refuse_unknown(j, "", {"comment", "recon", "support", "beam_hardening", "init", "init_fill"});
  Htc2022Scene s;
  // A "recon" section is a whole reconstruct config: the keys it leaves out
  // take configs/default.json's values, but grid_refinement is 1 (its "auto"
  // is dxct reconstruct's).
  if (j.contains("recon")) s.recon = parse_recon_config(j["recon"]);
  if (j.contains("recon") && !j["recon"].contains("grid_refinement")) s.recon.grid_refinement = 1;
  if (s.recon.grid_refinement == kAutoGridRefinement) {
    throw std::invalid_argument("the HTC2022 scene's recon.grid_refinement must be a factor (\"auto\" is dxct "
                                "reconstruct's)");
  }
  // What the scene's runs would not apply is refused, not ignored.
  require_no_detector_window(s.recon, "the HTC2022 scene reconstructs the challenge's sinogram as it is");
  if (j.contains("recon") && j["recon"].contains("refinement")) {
    throw std::invalid_argument("the HTC2022 scene's recon.refinement is not used (a grid_refinement factor runs "
                                "on the fine grid alone); remove it");
  }
  if (j.contains("support")) {
    const json& p = j["support"];
    if (!p.is_object()) throw std::invalid_argument("scene key 'support' must be an object");
    refuse_unknown(p, "support.", {"enabled", "edge_tau", "margin_mm", "rim_mm"});
    read_key(p, "support.", "enabled", s.support);
    read_key(p, "support.", "edge_tau", s.disc.edge_tau);
    read_key(p, "support.", "margin_mm", s.support_margin_mm);
    read_key(p, "support.", "rim_mm", s.support_rim_mm);
    if (!(s.support_rim_mm >= 0 && std::isfinite(s.support_rim_mm))) {
      throw std::invalid_argument("support.rim_mm must be >= 0 (0: no rim)");
    }
    if (!(s.disc.edge_tau > 0)) throw std::invalid_argument("support.edge_tau must be > 0");
    if (!std::isfinite(s.support_margin_mm)) throw std::invalid_argument("support.margin_mm must be finite");
  }
  read_key(j, "", "beam_hardening", s.beam_hardening);
  read_key(j, "", "init", s.init);
  read_key(j, "", "init_fill", s.init_fill);
  if (s.init != "sirt" && s.init != "support" && s.init != "tvr-dart") {
    throw std::invalid_argument("unknown scene init '" + s.init + "'; use one of: sirt, support, tvr-dart");
  }
  if (s.init == "support" && !s.support) {
    throw std::invalid_argument("scene init 'support' needs support.enabled");
  }
  if (!(s.init_fill >= 0 && s.init_fill <= 1)) throw std::invalid_argument("init_fill must be in [0, 1]");
  return s;
}

Htc2022Scene load_htc2022_scene(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument("cannot open scene config '" + path.string() + "'");
  json j;
  try {
    in >> j;
    return parse_htc2022_scene(j);
  } catch (const json::exception& e) {
    throw std::invalid_argument("scene config '" + path.string() + "' is not valid JSON: " + e.what());
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("scene config '" + path.string() + "': " + e.what());
  }
}

json to_json(const Htc2022Scene& s) {
  return json{{"recon", to_json(s.recon)},
              {"support",
               {{"enabled", s.support},
                {"edge_tau", s.disc.edge_tau},
                {"margin_mm", s.support_margin_mm},
                {"rim_mm", s.support_rim_mm}}},
              {"beam_hardening", s.beam_hardening},
              {"init", s.init},
              {"init_fill", s.init_fill}};
}

std::vector<int64_t> arc_indices(const std::vector<double>& angles_deg, double start_deg, double arc_deg) {
  std::vector<int64_t> out;
  // An arc past 360 degrees goes on from 0 (--starts 300 --arcs 90: 300-360
  // and 0-30 degrees), without a view at 0 degrees where the data has one
  // at 360 (the same view).
  auto within = [&](double a) { return a >= start_deg - 1e-6 && a <= start_deg + arc_deg + 1e-6; };
  const bool wraps = start_deg + arc_deg > 360.0 + 1e-6;
  auto measured = [&](double a) {
    return std::any_of(angles_deg.begin(), angles_deg.end(), [&](double b) { return std::abs(b - a) < 1e-6; });
  };
  for (size_t i = 0; i < angles_deg.size(); ++i) {
    const double a = angles_deg[i];
    if (within(a) || (wraps && within(a + 360.0) && !measured(a + 360.0))) out.push_back(static_cast<int64_t>(i));
  }
  return out;
}

Htc2022Run reconstruct_htc2022(const storage::Htc2022Sinogram& data, const std::vector<int64_t>& indices,
                               const storage::MaterialFile& materials, const Htc2022Scene& scene,
                               const std::string& method, int64_t volume_size) {
  if (indices.empty()) throw std::invalid_argument("no projections selected");
  if (method != "categorical" && method != "sirt" && method != "dart" && method != "fbp") {
    throw std::invalid_argument("unknown method '" + method + "'; use one of: categorical, sirt, dart, fbp");
  }
  if (scene.beam_hardening && materials.beam_hardening.empty()) {
    throw std::invalid_argument("the scene asks for beam_hardening but the materials file has no "
                                "beam_hardening.coefficients");
  }
  const auto t0 = Clock::now();
  const storage::ScanHeader full = storage::htc2022_scan_header(data, materials.materials, volume_size);
  const recon::ProjectionGeometry geometry = full.geometry.subset(indices);
  const int64_t cols = data.detectors;
  std::vector<float> tau(indices.size() * cols), weights(tau.size());
  for (size_t p = 0; p < indices.size(); ++p) {
    for (int64_t j = 0; j < cols; ++j) tau[p * cols + j] = static_cast<float>(data.sinogram[indices[p] * cols + j]);
  }
  // Log data as a scan's: non-finite depths get weight 0 (and depth 0), the
  // others the scene's ray weights, from the measured depths (before beam
  // hardening's linearization, which keeps a depth of 0 at 0).
  preprocessing::CorrectionOptions correction;
  correction.ray_weights = scene.recon.ray_weights;
  preprocessing::mask_log(tau.data(), tau.size(), tau.data(), weights.data(), correction);
  if (scene.beam_hardening) {
    preprocessing::linearize_beam_hardening(tau.data(), tau.size(), materials.beam_hardening,
                                            materials.beam_hardening_tau_max);
  }

  recon::ProjectorOptions po;
  po.kind = recon::parse_projector_kind(scene.recon.projector);
  // The grid the solver works on: the scan's, or refined (recon.grid_refinement;
  // labels come back by block majority at the end).
  const int refine = scene.recon.grid_refinement;
  const recon::VolumeGeometry grid = recon::refined_volume(full.volume, refine);
  std::unique_ptr<recon::Projector> projector = recon::make_projector(geometry, grid, po);
  Htc2022Run run;
  run.volume = full.volume;
  std::vector<uint8_t> mask;
  if (scene.support) {
    run.disc = recon::fit_disc_support(geometry, tau, scene.disc);
    mask = recon::disc_mask(grid, *run.disc, scene.support_margin_mm);
    const at::Tensor m =
        at::from_blob(mask.data(), {static_cast<int64_t>(mask.size())}, at::kByte).to(at::kFloat);
    projector = std::make_unique<recon::MaskedProjector>(std::move(projector), m);
    spdlog::debug("disc support: centre ({:.3f}, {:.3f}) mm, radius {:.3f} mm, {} edges, rms {:.3f} mm",
                  run.disc->cx_mm, run.disc->cy_mm, run.disc->radius_mm, run.disc->edges, run.disc->rms_mm);
  }
  recon::Problem problem;
  problem.projector = projector.get();
  problem.tau = at::from_blob(tau.data(), {static_cast<int64_t>(tau.size())}, at::kFloat).clone();
  problem.weights = at::from_blob(weights.data(), {static_cast<int64_t>(weights.size())}, at::kFloat).clone();
  for (const auto& m : materials.materials) problem.mu_per_mm.push_back(m.mu_per_mm);
  problem = recon::prepared(problem);

  at::Tensor labels;
  if (method == "categorical") {
    recon::CategoricalOptions options = recon::refined_grid_options(categorical_options(scene.recon), refine, full.volume);
    // init "support" without a support (--support false) falls back to the
    // solver's own start.
    const bool fill_support = scene.init == "support" && !mask.empty();
    if (fill_support) options.init = recon::InitKind::uniform;  // replaced below
    if (scene.init == "sirt") options.init = recon::InitKind::sirt;
    if (scene.init == "tvr-dart") options.init = recon::InitKind::tvr_dart;
    recon::CategoricalSolver solver(problem, options);
    if (fill_support) {
      const int64_t m = static_cast<int64_t>(problem.mu_per_mm.size());
      at::Tensor theta = at::zeros({static_cast<int64_t>(mask.size()), m}, at::kFloat);
      const at::Tensor inside =
          at::from_blob(mask.data(), {static_cast<int64_t>(mask.size())}, at::kByte).to(at::kBool);
      theta.select(1, 0).fill_(1.0f);
      theta.index_put_({inside, 0}, static_cast<float>(1.0 - scene.init_fill));
      theta.index_put_({inside, m - 1}, static_cast<float>(scene.init_fill));
      solver.set_theta(theta);
    }
    if (!mask.empty() && scene.support_rim_mm > 0) {
      solver.set_fixed_labels(rim_labels(grid, *run.disc, scene.support_rim_mm, mask,
                                         static_cast<int>(problem.mu_per_mm.size())));
    }
    const auto r = solver.run();
    if (!r.finite) throw std::runtime_error("the categorical solver diverged (NaN/inf)");
    labels = r.labels;
    run.iterations = r.iterations;
    run.mean_confidence = r.mean_confidence;
    if (!fill_support) {  // the support's fill is the scene's init, not one of the solver's starts
      run.start = r.start;
      log_start(r.start);
    }
  } else if (method == "sirt") {
    recon::SirtSolver sirt(problem, scene.recon.sirt);
    const auto r = sirt.run();
    labels = r.labels;
    run.iterations = r.iterations;
  } else if (method == "dart") {
    const auto r = recon::reconstruct_dart(problem, scene.recon.dart);
    labels = r.labels;
    run.iterations = r.iterations;
  } else {
    labels = recon::reconstruct_fbp(problem).labels;
    run.iterations = 1;
  }
  const at::Tensor l = labels.to(at::kByte).contiguous().reshape({-1});
  run.labels.assign(l.data_ptr<uint8_t>(), l.data_ptr<uint8_t>() + l.numel());
  if (!mask.empty()) {
    for (size_t i = 0; i < mask.size(); ++i) {
      if (!mask[i]) run.labels[i] = 0;
    }
  }
  if (refine > 1) run.labels = recon::downsample_labels(run.labels, grid.nz, grid.ny, grid.nx, refine);
  run.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return run;
}

}  // namespace dxct::apps
