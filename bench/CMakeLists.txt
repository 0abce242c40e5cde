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

# J of the truth against a categorical run's on one bench scene: is a miss
# the optimizer's or the objective's (docs/method.md, "Where J and the truth part").
add_executable(dxct_objective_probe objective_probe.cpp)
target_link_libraries(dxct_objective_probe PRIVATE dxct_commands CLI11::CLI11)
