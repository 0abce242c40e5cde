# Importers of measured data into scan folders. libmatio (Debian's
# libmatio-dev, found by pkg-config) is linked here only.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET GLOBAL matio)
add_library(dxct_import htc2022_import.cpp)
target_include_directories(dxct_import PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_import PUBLIC dxct_storage dxct_preprocessing
  PRIVATE PkgConfig::MATIO nlohmann_json::nlohmann_json)
