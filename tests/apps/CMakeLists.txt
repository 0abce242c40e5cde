dxct_add_test(dxct_apps_tests
  SOURCES test_recon_config.cpp test_commands.cpp test_live.cpp
  LIBS dxct_commands)
