# Importers of measured data into scan folders. libmatio (Debian's
# libmatio-dev) and libhdf5 (Debian's libhdf5-dev, C API), both found by
# pkg-config (FindHDF5 would need the C language enabled), are linked here
# only.
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET GLOBAL matio)
pkg_check_modules(HDF5 REQUIRED IMPORTED_TARGET GLOBAL hdf5)
add_library(dxct_import htc2022_import.cpp nexus_import.cpp)
target_include_directories(dxct_import PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_import PUBLIC dxct_storage dxct_preprocessing
  PRIVATE PkgConfig::MATIO PkgConfig::HDF5 nlohmann_json::nlohmann_json)
