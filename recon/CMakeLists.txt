# Geometry, materials and metrics: plain C++, shared by every module.
add_library(dxct_geometry
  geometry/geometry.cpp
  metrics/metrics.cpp)
target_include_directories(dxct_geometry PUBLIC ${PROJECT_SOURCE_DIR})

# The recon core: projectors and solvers. Depends on libtorch and TBB only.
add_library(dxct_recon
  projector/projector.cpp
  projector/cpu_ray_projector.cpp
  projector/cpu_matrix_projector.cpp
  solvers/problem.cpp
  solvers/simplex.cpp
  solvers/total_variation.cpp
  solvers/sirt_solver.cpp
  solvers/categorical_solver.cpp
  solvers/fbp_solver.cpp)
target_include_directories(dxct_recon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_recon PUBLIC dxct_geometry ${TORCH_LIBRARIES} TBB::tbb)

if(DXCT_WITH_CUDA)
  target_sources(dxct_recon PRIVATE projector/cuda/cuda_ray_projector.cu)
  target_compile_definitions(dxct_recon PUBLIC DXCT_WITH_CUDA=1)
endif()
