dxct_add_test(dxct_preprocessing_tests
  SOURCES test_flat_field.cpp
  LIBS dxct_preprocessing)
