// EXPECT that a call throws an exception of type E whose message contains
// a text (the message says what is wrong and how to fix it; the test checks
// that part of it).
#pragma once

#include <string>

#include <gtest/gtest.h>

namespace dxct::test_support {

template <class E, class F>
void expect_throw_with(F&& call, const std::string& text) {
  try {
    call();
    ADD_FAILURE() << "no exception; expected one saying '" << text << "'";
  } catch (const E& e) {
    EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
  }
}

}  // namespace dxct::test_support
