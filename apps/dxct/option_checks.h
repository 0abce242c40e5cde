// Checks of command-line values shared by the commands.
#pragma once

#include <algorithm>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "acquisition/simulation/phantom.h"

namespace dxct::apps {

// Each value once: a repeated one would run the same work again and count
// it twice. Throws std::invalid_argument naming `flag` and the value.
template <typename T>
void refuse_repeats(const std::vector<T>& values, const std::string& flag, const std::string& what) {
  for (size_t i = 0; i < values.size(); ++i) {
    if (std::find(values.begin(), values.begin() + i, values[i]) != values.begin() + i) {
      std::ostringstream v;
      v << values[i];
      throw std::invalid_argument(flag + " names " + what + " " + v.str() + " twice; give each once");
    }
  }
}

// The phantom generator's feature scale (acquisition/simulation/phantom.h),
// refused under the flag's name before any work starts.
inline void check_feature_scale(double value, const std::string& flag) {
  if (!(value >= 1.0 && value <= acquisition::kMaxFeatureScale)) {
    std::ostringstream msg;
    msg << flag << " must be between 1 (the finest features) and " << acquisition::kMaxFeatureScale << ", got "
        << value;
    throw std::invalid_argument(msg.str());
  }
}

// The phantom generator's material count, likewise.
inline void check_phantom_materials(int value, const std::string& flag) {
  if (value < acquisition::kMinPhantomMaterials || value > acquisition::kMaxPhantomMaterials) {
    throw std::invalid_argument(flag + " must be between " + std::to_string(acquisition::kMinPhantomMaterials) +
                                " and " + std::to_string(acquisition::kMaxPhantomMaterials) +
                                " (air and the phantom's materials), got " + std::to_string(value));
  }
}

}  // namespace dxct::apps
