add_library(dxct_storage atomic_file.cpp tiff_io.cpp scan_folder.cpp scan_store.cpp)
target_include_directories(dxct_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_storage PUBLIC dxct_geometry dxct_preprocessing
  ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
# libtiff (4.5: TIFFOpenExt) checks that a TIFF is whole before OpenCV decodes it.
target_link_libraries(dxct_storage PRIVATE TIFF::TIFF)

# Importers of other formats (HTC2022 .mat via libmatio).
add_subdirectory(import)
