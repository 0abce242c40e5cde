// A GoogleTest fixture with a fresh, uniquely named temporary folder per test
// (dir_), removed afterwards even when a test made it read-only.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <random>
#include <string>

#include <gtest/gtest.h>

namespace dxct::test_support {

class TempDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::random_device device;
    dir_ = std::filesystem::temp_directory_path() /
           ("dxct_" + std::string(info->test_suite_name()) + "_" + std::to_string(::getpid()) +
            "_" + std::to_string(device()));
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    std::filesystem::permissions(dir_, std::filesystem::perms::owner_all,
                                 std::filesystem::perm_options::add, ec);
    std::filesystem::remove_all(dir_, ec);
  }

  std::filesystem::path dir_;
};

}  // namespace dxct::test_support
