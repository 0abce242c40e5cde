// The known materials of a scene, in label order (label k = materials[k]).
#pragma once

#include <string>
#include <vector>

namespace dxct::recon {

struct Material {
  std::string name;
  double mu_per_mm = 0.0;  // linear attenuation coefficient, 1/mm
};

// Throws std::invalid_argument when there are fewer than two materials, a
// coefficient is not finite, or two materials share a coefficient.
void validate_materials(const std::vector<Material>& materials);

}  // namespace dxct::recon
