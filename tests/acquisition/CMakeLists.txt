dxct_add_test(dxct_acquisition_tests
  SOURCES test_phantom.cpp test_angles.cpp
  LIBS dxct_simulation)
dxct_add_test(dxct_protocol_tests
  SOURCES test_protocol.cpp
  LIBS dxct_protocol)
