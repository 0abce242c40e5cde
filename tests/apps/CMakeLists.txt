dxct_add_test(dxct_apps_tests
  SOURCES test_recon_config.cpp test_commands.cpp test_outputs.cpp test_live.cpp test_live_monitor.cpp test_bench_command.cpp test_bench_scenes.cpp test_tune_command.cpp
  LIBS dxct_commands
  SERIAL "Live.*:LiveMonitor.*")
# test_live.cpp runs the dxct binary as a child process (kill -9 and restart).
add_dependencies(dxct_apps_tests dxct)
target_compile_definitions(dxct_apps_tests PRIVATE DXCT_BINARY="$<TARGET_FILE:dxct>")
# Measured data (issue 5): import htc2022, calibrate, bench-htc2022 on
# synthetic .mat files written with libmatio.
dxct_add_test(dxct_real_data_apps_tests
  SOURCES test_real_data_commands.cpp
  LIBS dxct_commands PkgConfig::MATIO)
# calibrate-image: its Gaussian mixture (OpenCV EM) on synthetic values, and
# the command on .nxs images written with libhdf5.
dxct_add_test(dxct_value_mixture_tests
  SOURCES test_value_mixture.cpp test_calibrate_image.cpp
  LIBS dxct_commands PkgConfig::HDF5)
