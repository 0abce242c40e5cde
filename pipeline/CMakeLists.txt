# Pipeline stages that join the modules (acquisition -> storage -> recon).
add_library(dxct_pipeline store_sink.cpp)
target_include_directories(dxct_pipeline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_pipeline PUBLIC dxct_tcp dxct_storage nlohmann_json::nlohmann_json)
