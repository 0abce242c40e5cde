add_library(dxct_preprocessing flat_field.cpp)
target_include_directories(dxct_preprocessing PUBLIC ${PROJECT_SOURCE_DIR})
