dxct_add_test(dxct_storage_tests
  SOURCES test_scan_folder.cpp test_tiff_io.cpp test_atomic_file.cpp test_scan_store.cpp
  LIBS dxct_storage)
# The HTC2022 importer; the tests write their .mat files with libmatio.
dxct_add_test(dxct_import_tests
  SOURCES test_htc2022_import.cpp
  LIBS dxct_import PkgConfig::MATIO)
# The CIL NeXus importer; the tests write their .nxs files with libhdf5.
dxct_add_test(dxct_nexus_import_tests
  SOURCES test_nexus_import.cpp
  LIBS dxct_import PkgConfig::HDF5)
