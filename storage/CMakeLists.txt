add_library(dxct_storage atomic_file.cpp tiff_io.cpp scan_folder.cpp scan_store.cpp)
target_include_directories(dxct_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_storage PUBLIC dxct_geometry dxct_preprocessing
  ${OpenCV_LIBS} TIFF::TIFF nlohmann_json::nlohmann_json)

# Importers of other formats (HTC2022 .mat via libmatio).
add_subdirectory(import)
