# One test executable per module; test files are named after the source file
# they test. dxct_add_test(NAME SOURCES... LIBS ...)
function(dxct_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "DXCT_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
endfunction()

add_subdirectory(recon)
if(NOT DXCT_RECON_ONLY)
  add_subdirectory(preprocessing)
  add_subdirectory(storage)
  add_subdirectory(acquisition)
  add_subdirectory(pipeline)
  add_subdirectory(web)
  add_subdirectory(apps)
endif()
