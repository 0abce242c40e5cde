dxct_add_test(dxct_acquisition_tests
  SOURCES test_phantom.cpp test_angles.cpp
  LIBS dxct_simulation)
dxct_add_test(dxct_protocol_tests
  SOURCES test_protocol.cpp
  LIBS dxct_protocol)
dxct_add_test(dxct_tcp_tests
  SOURCES test_tcp_server.cpp test_tcp_sender.cpp
  LIBS dxct_tcp)
dxct_add_test(dxct_replay_tests
  SOURCES test_scan_messages.cpp
  LIBS dxct_replay dxct_storage)
