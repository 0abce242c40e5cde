#include <cmath>
#include <fstream>
#include <stdexcept>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/outputs.h"
#include "apps/dxct/real_data_commands.h"
#include "preprocessing/beam_hardening.h"
#include "recon/calibration/material_calibration.h"
#include "recon/projector/projector.h"
#include "storage/scan_folder.h"

namespace dxct::apps {

namespace {

at::Tensor as_tensor(const std::vector<float>& v) {
  return at::from_blob(const_cast<float*>(v.data()), {static_cast<int64_t>(v.size())}, at::kFloat).clone();
}

// Whether `dxct import htc2022 --beam-hardening` made this scan folder: its
// import.json's beam_hardening is the list of coefficients it applied.
bool linearized_on_import(const std::filesystem::path& folder) {
  std::ifstream in(folder / "import.json");
  if (!in) return false;
  const nlohmann::json provenance = nlohmann::json::parse(in, nullptr, false);
  return provenance.is_object() && provenance.contains("beam_hardening") && provenance["beam_hardening"].is_array();
}

}  // namespace

void run_calibrate(const CalibrateCommand& c) {
  if (c.scans.empty()) throw std::invalid_argument("calibrate needs at least one scan folder");
  if (c.beam_hardening_degree && (*c.beam_hardening_degree < 1 || *c.beam_hardening_degree > 8)) {
    throw std::invalid_argument("--beam-hardening degree must be 1..8");
  }
  recon::ProjectorOptions po;
  po.kind = recon::parse_projector_kind(c.projector);
  std::vector<recon::Material> materials;
  std::unique_ptr<recon::MaterialCalibration> cal;
  nlohmann::json scans = nlohmann::json::array();
  for (const auto& folder : c.scans) {
    if (c.beam_hardening_degree && linearized_on_import(folder)) {
      throw std::invalid_argument("scan '" + folder.string() +
                                  "' was linearized when imported (its import.json names beam_hardening "
                                  "coefficients): a beam-hardening fit is for raw depths; import the scan again "
                                  "without --beam-hardening");
    }
    const storage::Scan scan = storage::read_scan_folder(folder);
    if (scan.truth.empty()) {
      throw std::invalid_argument("scan '" + folder.string() +
                                  "' has no truth; calibration needs a known segmentation");
    }
    if (!cal) {
      materials = scan.header.materials;
      cal = std::make_unique<recon::MaterialCalibration>(static_cast<int>(materials.size()));
    } else if (scan.header.materials.size() != materials.size()) {
      throw std::invalid_argument("scan '" + folder.string() + "' has " +
                                  std::to_string(scan.header.materials.size()) +
                                  " materials, the first scan " + std::to_string(materials.size()));
    } else {
      // Each label must mean the same material in every scan, and the held
      // mu must be one value.
      for (size_t k = 0; k < materials.size(); ++k) {
        if (scan.header.materials[k].name != materials[k].name) {
          throw std::invalid_argument("scan '" + folder.string() + "' names label " + std::to_string(k) + " '" +
                                      scan.header.materials[k].name + "', the first scan '" + materials[k].name +
                                      "'; list the same materials in the same order in every scan");
        }
      }
      if (!c.fit_all && scan.header.materials[0].mu_per_mm != materials[0].mu_per_mm) {
        throw std::invalid_argument("scan '" + folder.string() + "' gives " + materials[0].name + " mu " +
                                    std::to_string(scan.header.materials[0].mu_per_mm) + ", the first scan " +
                                    std::to_string(materials[0].mu_per_mm) +
                                    "; the held mu must be one value: make them equal or use --fit-all");
      }
    }
    const auto projector = recon::make_projector(scan.header.geometry, scan.header.volume, po);
    cal->add(*projector, as_tensor(scan.tau), as_tensor(scan.weights), scan.truth);
    spdlog::info("{}: {} projections, {} rays", folder.string(), scan.header.geometry.projection_count(),
                 scan.tau.size());
    scans.push_back(std::filesystem::absolute(folder).string());
  }
  std::vector<std::optional<double>> fixed(materials.size());
  if (!c.fit_all) fixed[0] = materials[0].mu_per_mm;
  const recon::CalibrationFit fit = cal->solve(fixed);
  nlohmann::json mats = nlohmann::json::array();
  for (size_t k = 0; k < materials.size(); ++k) {
    if (!fixed[k] && !(fit.mu_per_mm[k] > -1e300)) throw std::runtime_error("calibration failed");
    mats.push_back({{"name", materials[k].name}, {"mu_per_mm", fit.mu_per_mm[k]}});
    spdlog::info("{}: mu = {:.6g} /mm{}", materials[k].name, fit.mu_per_mm[k], fixed[k] ? " (held)" : "");
  }
  spdlog::info("relative residual ||A mu(labels) - tau|| / ||tau|| = {:.4f} over {} rays",
               fit.relative_residual(), fit.rays);
  nlohmann::json out{
      {"materials", mats},
      {"calibration",
       {{"method", "least squares over the per-label mu: min sum_r w_r (sum_k mu_k (A 1_k)_r - tau_r)^2"},
        {"scans", scans},
        {"held", c.fit_all ? "none" : materials[0].name},
        {"rays", fit.rays},
        {"relative_residual", fit.relative_residual()}}}};
  if (c.beam_hardening_degree) {
    // Fit tau_lin = sum c_k tau^k to the linear model of the calibrated mu.
    std::vector<float> measured, target, weights;
    const auto& p = cal->label_projections();
    const at::Tensor mu = at::tensor(std::vector<float>(fit.mu_per_mm.begin(), fit.mu_per_mm.end()));
    for (size_t s = 0; s < p.size(); ++s) {
      const at::Tensor model = (p[s] * mu.reshape({-1, 1})).sum(0).contiguous();
      const at::Tensor t = cal->taus()[s].contiguous(), w = cal->weights()[s].contiguous();
      measured.insert(measured.end(), t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
      target.insert(target.end(), model.data_ptr<float>(), model.data_ptr<float>() + model.numel());
      weights.insert(weights.end(), w.data_ptr<float>(), w.data_ptr<float>() + w.numel());
    }
    const auto coefficients = preprocessing::fit_beam_hardening(measured.data(), target.data(), weights.data(),
                                                                measured.size(), *c.beam_hardening_degree);
    // The fit holds over the measured depths only; there it must increase,
    // or two depths would map to one (a high degree can turn).
    double tau_max = 0;
    for (size_t i = 0; i < measured.size(); ++i) {
      if (weights[i] > 0 && std::isfinite(measured[i])) tau_max = std::max(tau_max, static_cast<double>(measured[i]));
    }
    for (int step = 0; step <= 1000; ++step) {
      const double t = tau_max * step / 1000.0;
      if (!(preprocessing::beam_hardening_slope(coefficients, t) > 0)) {
        throw std::invalid_argument("the degree-" + std::to_string(*c.beam_hardening_degree) +
                                    " beam-hardening polynomial does not increase at tau " + std::to_string(t) +
                                    " (the measured depths reach " + std::to_string(tau_max) +
                                    "): it would map two depths to one; use a lower --beam-hardening degree");
      }
    }
    std::vector<float> lin = measured;
    preprocessing::linearize_beam_hardening(lin.data(), lin.size(), coefficients);
    double before = 0, after = 0, norm = 0;
    for (size_t i = 0; i < lin.size(); ++i) {
      if (!(weights[i] > 0)) continue;
      before += weights[i] * std::pow(measured[i] - target[i], 2);
      after += weights[i] * std::pow(lin[i] - target[i], 2);
      norm += weights[i] * std::pow(target[i], 2);
    }
    const double rel_before = std::sqrt(before / norm), rel_after = std::sqrt(after / norm);
    spdlog::info("beam hardening (degree {}): relative misfit to the linear model {:.4f} -> {:.4f}",
                 *c.beam_hardening_degree, rel_before, rel_after);
    spdlog::info("beam hardening fitted on depths up to {:.4g}; beyond them it goes on as its tangent", tau_max);
    out["beam_hardening"] = {{"coefficients", coefficients},
                             {"degree", *c.beam_hardening_degree},
                             {"tau_max", tau_max},
                             {"relative_misfit_before", rel_before},
                             {"relative_misfit_after", rel_after}};
  }
  write_output_file(c.out, out.dump(2) + "\n");
  spdlog::info("wrote {}", c.out.string());
}

}  // namespace dxct::apps
