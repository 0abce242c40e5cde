// Checks of command-line values shared by the commands.
#pragma once

#include <algorithm>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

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

}  // namespace dxct::apps
