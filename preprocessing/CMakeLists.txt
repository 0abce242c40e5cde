add_library(dxct_preprocessing flat_field.cpp beam_hardening.cpp detector_window.cpp)
target_include_directories(dxct_preprocessing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_preprocessing PUBLIC ${OpenCV_LIBS})
