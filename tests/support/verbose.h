// Diagnostic prints in tests: on when DXCT_TEST_VERBOSE is set.
#pragma once

#include <cstdlib>

namespace dxct::test_support {

inline bool verbose() { return std::getenv("DXCT_TEST_VERBOSE") != nullptr; }

}  // namespace dxct::test_support
