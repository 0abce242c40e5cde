# The live monitor (docs/monitor.md): a Boost.Beast HTTP server with one
# page, server-sent events and PNG label images. No libtorch here.
find_package(Boost REQUIRED)

# The page is embedded at build time: editing static/monitor.html regenerates
# monitor_page.cpp.
set(DXCT_MONITOR_PAGE_CPP ${CMAKE_CURRENT_BINARY_DIR}/monitor_page.cpp)
add_custom_command(
  OUTPUT ${DXCT_MONITOR_PAGE_CPP}
  COMMAND ${CMAKE_COMMAND}
    -DINPUT=${CMAKE_CURRENT_SOURCE_DIR}/static/monitor.html
    -DOUTPUT=${DXCT_MONITOR_PAGE_CPP}
    -DNAMESPACE=dxct::web -DFUNCTION=monitor_page
    -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_file.cmake
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/static/monitor.html
    ${CMAKE_CURRENT_SOURCE_DIR}/embed_file.cmake
  COMMENT "Embedding web/static/monitor.html"
  VERBATIM)

add_library(dxct_web monitor_server.cpp ${DXCT_MONITOR_PAGE_CPP})
target_include_directories(dxct_web PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_web PUBLIC Threads::Threads
  PRIVATE Boost::headers ${OpenCV_LIBS}
  nlohmann_json::nlohmann_json spdlog::spdlog)
