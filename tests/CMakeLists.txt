# One test executable per module; test files are named after the source file
# they test. dxct_add_test(NAME SOURCES... LIBS ... [SERIAL gtest-filter])
# SERIAL names the tests that ctest runs alone (RUN_SERIAL): end-to-end runs
# of dxct live, whose refinement thread runs under SCHED_IDLE and so gets no
# CPU at all while a parallel test keeps both cores busy (a 0.3 s test took
# 43 s next to two busy loops, and a scan then ended before the kill that
# its test was about).
function(dxct_add_test name)
  cmake_parse_arguments(ARG "" "SERIAL" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gtest_main)
  # A hung test fails after 5 minutes instead of holding CI to its limit
  # (the slowest tests take 40-65 s on 2 cores).
  set(properties ENVIRONMENT "DXCT_SOURCE_DIR=${PROJECT_SOURCE_DIR}" TIMEOUT 300)
  if(ARG_SERIAL)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "${ARG_SERIAL}"
      PROPERTIES ${properties} RUN_SERIAL TRUE)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 TEST_FILTER "-${ARG_SERIAL}"
      PROPERTIES ${properties})
  else()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES ${properties})
  endif()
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
