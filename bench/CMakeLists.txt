# Benchmark programs (Google Benchmark), not part of the test suite.
add_executable(dxct_step_bench step_bench.cpp)
target_link_libraries(dxct_step_bench PRIVATE dxct_recon benchmark::benchmark)
