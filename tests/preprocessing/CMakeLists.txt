dxct_add_test(dxct_preprocessing_tests
  SOURCES test_flat_field.cpp test_beam_hardening.cpp test_detector_window.cpp
  LIBS dxct_preprocessing)
