// The dxct commands, callable in-process (the CLI in main.cpp parses flags
// into these option structs). Each throws std::exception with a message that
// names the problem and its fix; nothing is written before the inputs have
// been read and checked.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>

namespace dxct::apps {

// dxct phantom: a benchmark phantom (label TIFF) and a template scan.json
// (geometry, volume, materials) to simulate it with.
struct PhantomCommand {
  std::filesystem::path out;  // folder: labels.tif, scan.json (template)
  std::string kind = "mixed";
  int64_t size = 128;
  int materials = 5;
  int dims = 2;
  uint64_t seed = 0;
  int supersample = 1;           // phantom finer than the template grid
  double feature_scale = 1.0;    // > 1: coarser features
  std::string geometry = "parallel2d";
  int views = 20;
  std::string angles = "golden";  // golden (over 360) or arc
  double arc_deg = 180.0;
  int64_t detector_cols = 0;      // 0: 1.5 x size
  int64_t detector_rows = 0;      // 3D; 0: 1.5 x size
  double mu_max_per_mm = 0.04;    // materials evenly spaced in [0, mu_max]
  double voxel_mm = 1.0;
};
void run_phantom(const PhantomCommand& command);

// dxct simulate: render a label image/volume through the forward model.
struct SimulateCommand {
  std::filesystem::path like;     // a scan folder or scan.json (template)
  std::filesystem::path phantom;  // uint8 label TIFF
  std::filesystem::path out;      // scan folder to write
  std::optional<double> photons;  // intensity data with Poisson noise
  uint64_t seed = 0;
};
void run_simulate(const SimulateCommand& command);

// dxct reconstruct.
struct ReconstructCommand {
  std::filesystem::path scan;
  std::filesystem::path out;
  std::string method = "categorical";
  std::optional<int> iterations;
  std::optional<std::filesystem::path> config;
  std::optional<std::string> projector;
  bool progress = true;  // a progress bar when stderr is a terminal
};
void run_reconstruct(const ReconstructCommand& command);

}  // namespace dxct::apps
