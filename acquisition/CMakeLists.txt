# Synthetic sources: phantoms and angle sets (plain C++).
add_library(dxct_simulation simulation/phantom.cpp simulation/angles.cpp)
target_include_directories(dxct_simulation PUBLIC ${PROJECT_SOURCE_DIR})
