# Benchmark programs (Google Benchmark), not part of the test suite.
add_executable(dxct_step_bench step_bench.cpp)
target_link_libraries(dxct_step_bench PRIVATE dxct_recon benchmark::benchmark)

add_executable(dxct_ingest_bench ingest_bench.cpp)
target_link_libraries(dxct_ingest_bench PRIVATE dxct_pipeline)

# Baselines against the categorical method (plain program, CSV on stdout).
add_executable(dxct_baselines_bench baselines_bench.cpp)
target_link_libraries(dxct_baselines_bench PRIVATE dxct_recon dxct_simulation)

# Listing frames in a long live recording (scan.json rewritten per batch).
add_executable(dxct_storage_bench storage_bench.cpp)
target_link_libraries(dxct_storage_bench PRIVATE dxct_storage benchmark::benchmark)
