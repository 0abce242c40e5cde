dxct_add_test(dxct_storage_tests
  SOURCES test_scan_folder.cpp test_tiff_io.cpp test_atomic_file.cpp test_scan_store.cpp
  LIBS dxct_storage)
