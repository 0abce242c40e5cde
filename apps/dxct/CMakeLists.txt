# The command-line front end. Command logic lives in a library so the tests
# can run it in-process.
add_library(dxct_commands
  recon_config.cpp
  outputs.cpp
  progress_bar.cpp
  phantom_command.cpp
  simulate_command.cpp
  methods.cpp
  bench_scenes.cpp
  plots.cpp
  bench_command.cpp
  tune_command.cpp
  reconstruct_command.cpp
  live_command.cpp
  replay_command.cpp
  import_command.cpp
  calibrate_command.cpp
  value_mixture.cpp
  calibrate_image_command.cpp
  montage_command.cpp
  htc2022_scene.cpp
  bench_htc2022_command.cpp)
target_include_directories(dxct_commands PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_commands PUBLIC dxct_recon dxct_storage dxct_simulation
  dxct_pipeline dxct_replay dxct_import dxct_web
  dxct_common ${OpenCV_LIBS} nlohmann_json::nlohmann_json spdlog::spdlog)

add_executable(dxct main.cpp)
target_link_libraries(dxct PRIVATE dxct_commands CLI11::CLI11)
