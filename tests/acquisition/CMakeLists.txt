dxct_add_test(dxct_acquisition_tests
  SOURCES test_phantom.cpp test_angles.cpp
  LIBS dxct_simulation)
