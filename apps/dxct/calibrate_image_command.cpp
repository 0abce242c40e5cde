#include <cmath>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/real_data_commands.h"
#include "apps/dxct/value_mixture.h"
#include "recon/geometry/materials.h"
#include "storage/atomic_file.h"
#include "storage/import/nexus_import.h"

namespace dxct::apps {

void run_calibrate_image(const CalibrateImageCommand& c) {
  if (c.names.empty()) {
    throw std::invalid_argument("give the materials' names in increasing mu, e.g. --names air plastic gel");
  }
  if (c.radius_mm && !(*c.radius_mm > 0)) {
    throw std::invalid_argument("--radius-mm must be > 0, found " + std::to_string(*c.radius_mm));
  }
  const storage::NexusImage image = storage::read_nexus_image(c.image);
  std::vector<float> values;
  for (int64_t i = 0; i < image.ny; ++i) {
    for (int64_t j = 0; j < image.nx; ++j) {
      const double x = (j - 0.5 * (image.nx - 1)) * image.voxel_x_mm;
      const double y = (0.5 * (image.ny - 1) - i) * image.voxel_y_mm;
      const float v = image.values[i * image.nx + j];
      if (std::isfinite(v) && (!c.radius_mm || std::hypot(x, y) <= *c.radius_mm)) values.push_back(v);
    }
  }
  const int k = static_cast<int>(c.names.size());
  const ValueMixture fit = fit_value_mixture(values, k);
  nlohmann::json bic = nlohmann::json::object();
  for (int m = 1; m <= 5; ++m) {
    // The comparison only where the pixels support m components (10 each,
    // as fit_value_mixture needs); null otherwise.
    if (m != k && values.size() < static_cast<size_t>(10 * m)) {
      bic[std::to_string(m)] = nullptr;
      spdlog::info("{} components: too few pixels ({}) for a BIC", m, values.size());
      continue;
    }
    const double b = m == k ? fit.bic : fit_value_mixture(values, m).bic;
    bic[std::to_string(m)] = b;
    spdlog::info("{} components: BIC {:.1f}", m, b);
  }
  std::vector<recon::Material> materials;
  nlohmann::json components = nlohmann::json::array();
  for (int m = 0; m < k; ++m) {
    const auto& comp = fit.components[m];
    materials.push_back({c.names[m], comp.mean});
    components.push_back({{"name", c.names[m]}, {"mean", comp.mean}, {"sd", comp.sd}, {"weight", comp.weight}});
    spdlog::info("{}: mu {:.6f} /mm (sd {:.6f}, {:.1f}% of the pixels)", c.names[m], comp.mean, comp.sd,
                 100.0 * comp.weight);
  }
  recon::validate_materials(materials);
  nlohmann::json out;
  out["materials"] = nlohmann::json::array();
  for (const auto& m : materials) out["materials"].push_back({{"name", m.name}, {"mu_per_mm", m.mu_per_mm}});
  out["calibration"] = {
      {"method", "Gaussian mixture (OpenCV EM) of the reference's values, one component per material"},
      {"reference", c.image.filename().string()},
      {"radius_mm", c.radius_mm ? nlohmann::json(*c.radius_mm) : nlohmann::json("whole image")},
      {"pixels", values.size()},
      {"components", components},
      {"bic_by_components", bic}};
  storage::write_text_atomic(c.out, out.dump(2) + "\n");
  spdlog::info("wrote {}", c.out.string());
}

}  // namespace dxct::apps
