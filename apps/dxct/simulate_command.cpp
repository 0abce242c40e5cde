#include <cmath>
#include <fstream>
#include <random>
#include <stdexcept>

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/commands.h"
#include "recon/geometry/label_grid.h"
#include "recon/projector/projector.h"
#include "storage/scan_folder.h"
#include "storage/tiff_io.h"

namespace dxct::apps {

namespace {

// Geometry, volume and materials of a template (a scan folder or a JSON
// file); its data section, if any, is not read.
storage::ScanHeader read_template(const std::filesystem::path& like) {
  const std::filesystem::path file =
      std::filesystem::is_directory(like) ? like / "scan.json" : like;
  std::ifstream in(file);
  if (!in) {
    throw std::invalid_argument("cannot open template '" + file.string() +
                                "'; --like takes a scan folder or its scan.json");
  }
  nlohmann::json j;
  try {
    in >> j;
  } catch (const nlohmann::json::exception& e) {
    throw std::invalid_argument("template '" + file.string() + "' is not valid JSON: " + e.what());
  }
  j["data"] = {{"kind", "log"}, {"projections", "projections.tif"}};
  j.erase("truth");
  return storage::parse_scan_header(j);
}

}  // namespace

void run_simulate(const SimulateCommand& c) {
  storage::ScanHeader h = read_template(c.like);
  const storage::LabelVolume phantom = storage::read_label_tiff(c.phantom);
  const int64_t pz = phantom.nz, py = phantom.ny, px = phantom.nx;
  if (phantom.labels.empty()) {
    throw std::invalid_argument("phantom '" + c.phantom.string() + "' holds no labels");
  }
  const std::vector<uint8_t>& labels = phantom.labels;
  const auto& v = h.volume;
  // The phantom may be an integer factor finer than the template's grid
  // (in 2D one slice).
  if (px % v.nx != 0 || py % v.ny != 0 || pz % v.nz != 0 || px / v.nx != py / v.ny ||
      (v.nz > 1 ? pz / v.nz != px / v.nx : pz != 1)) {
    throw std::invalid_argument("phantom is " + std::to_string(pz) + " x " + std::to_string(py) +
                                " x " + std::to_string(px) + " but the template volume is " +
                                std::to_string(v.nz) + " x " + std::to_string(v.ny) + " x " +
                                std::to_string(v.nx) +
                                "; the phantom must match it or be an integer multiple of it");
  }
  const int factor = static_cast<int>(px / v.nx);
  for (uint8_t l : labels) {
    if (l >= h.materials.size()) {
      throw std::invalid_argument("phantom has label " + std::to_string(l) + " but the template has " +
                                  std::to_string(h.materials.size()) + " materials");
    }
  }
  if (c.photons && !(*c.photons >= 1 && *c.photons <= 65000)) {
    throw std::invalid_argument("--photons must be in [1, 65000] (uint16 counts)");
  }

  const recon::VolumeGeometry fine = recon::refined_volume(v, factor);
  recon::ProjectorOptions po;
  const auto projector = recon::make_projector(h.geometry, fine, po);
  std::vector<float> mu(labels.size());
  for (size_t i = 0; i < labels.size(); ++i) mu[i] = static_cast<float>(h.materials[labels[i]].mu_per_mm);
  const at::Tensor x = at::from_blob(mu.data(), {static_cast<int64_t>(mu.size())}, at::kFloat);
  const at::Tensor tau = projector->forward(x).reshape({-1}).contiguous();
  const float* tp = tau.data_ptr<float>();

  const std::vector<uint8_t> truth =
      factor == 1 ? labels : recon::downsample_labels(labels, pz, py, px, factor);
  h.truth = "truth.tif";
  if (!c.photons) {
    storage::LogProjections data;
    data.tau.assign(tp, tp + tau.numel());
    h.data_kind = "log";
    h.projections = "projections.tif";
    storage::write_scan_folder(c.out, h, data, truth);
  } else {
    // Counts ~ Poisson(N exp(-tau)) on top of a dark level; flat and dark are
    // their expected values (as after averaging many calibration frames).
    const double dark_level = 100.0;
    std::mt19937_64 rng(c.seed);
    storage::IntensityProjections data;
    data.counts.resize(static_cast<size_t>(tau.numel()));
    for (int64_t r = 0; r < tau.numel(); ++r) {
      std::poisson_distribution<int64_t> poisson(*c.photons * std::exp(-static_cast<double>(tp[r])));
      data.counts[r] = static_cast<uint16_t>(std::min<int64_t>(65535, poisson(rng) + static_cast<int64_t>(dark_level)));
    }
    const size_t frame = static_cast<size_t>(h.geometry.rows * h.geometry.cols);
    data.flat.assign(frame, static_cast<uint16_t>(std::lround(*c.photons + dark_level)));
    data.dark.assign(frame, static_cast<uint16_t>(dark_level));
    h.data_kind = "intensity";
    h.projections = "projections.tif";
    h.flat = "flat.tif";
    h.dark = "dark.tif";
    storage::write_scan_folder(c.out, h, data, truth);
  }
  spdlog::info("simulated {} projections ({} data{}) into {}", h.geometry.projection_count(),
               h.data_kind, factor > 1 ? ", phantom " + std::to_string(factor) + "x finer" : "",
               c.out.string());
}

}  // namespace dxct::apps
