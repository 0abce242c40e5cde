# Pipeline stages that join the modules (acquisition -> storage ->
# preprocessing -> recon): the storage sink, the preprocessing stage and the
# refinement rounds, threads joined by bounded queues.
add_library(dxct_pipeline store_sink.cpp view_preprocessor.cpp live_refiner.cpp live_pipeline.cpp)
target_include_directories(dxct_pipeline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_pipeline PUBLIC dxct_tcp dxct_storage dxct_preprocessing dxct_recon
  nlohmann_json::nlohmann_json spdlog::spdlog TBB::tbb)
