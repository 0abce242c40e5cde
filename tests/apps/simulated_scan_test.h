// A fixture for the command tests: a temporary folder, a small simulated
// scan made with `dxct phantom` + `dxct simulate`, and JSON reading.
#pragma once

#include <filesystem>
#include <fstream>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "apps/dxct/commands.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::apps {

class SimulatedScanTest : public dxct::test_support::TempDirTest {
 protected:
  // dir_/phantom (labels.tif + template) and the simulated scan dir_/NAME:
  // 2D 48^2 with 24 views, or 3D 16^3 with 16 views; 3 materials.
  std::filesystem::path make_scan(int dims, const std::string& geometry,
                                  std::optional<double> photons = {},
                                  const std::string& name = "scan") {
    PhantomCommand p;
    p.out = dir_ / "phantom";
    p.size = dims == 2 ? 48 : 16;
    p.dims = dims;
    p.materials = 3;
    p.geometry = geometry;
    p.views = dims == 2 ? 24 : 16;
    run_phantom(p);
    return simulate(p.out, name, photons);
  }

  // `dxct simulate` of the phantom folder's labels.tif through its template
  // (scan.json): the scan folder dir_/NAME.
  std::filesystem::path simulate(const std::filesystem::path& phantom, const std::string& name,
                                 std::optional<double> photons = {}) {
    SimulateCommand s;
    s.like = phantom;
    s.phantom = phantom / "labels.tif";
    s.out = dir_ / name;
    s.photons = photons;
    run_simulate(s);
    return s.out;
  }

  static nlohmann::json read_json(const std::filesystem::path& path) {
    std::ifstream in(path);
    return nlohmann::json::parse(in);
  }
};

}  // namespace dxct::apps
