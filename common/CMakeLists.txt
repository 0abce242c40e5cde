add_library(dxct_common INTERFACE)
target_include_directories(dxct_common INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_common INTERFACE spdlog::spdlog)
