# Geometry, materials and metrics: plain C++, shared by every module.
add_library(dxct_geometry
  geometry/geometry.cpp
  geometry/label_grid.cpp
  metrics/metrics.cpp
  metrics/mcc.cpp
  priors/disc_support.cpp)
target_include_directories(dxct_geometry PUBLIC ${PROJECT_SOURCE_DIR})

# The recon core: projectors and solvers. Depends on libtorch and TBB only.
add_library(dxct_recon
  projector/projector.cpp
  projector/cpu_ray_projector.cpp
  projector/cpu_matrix_projector.cpp
  projector/matrix_rows.cpp
  projector/view_rows_projector.cpp
  projector/differentiable_projection.cpp
  solvers/problem.cpp
  solvers/simplex.cpp
  solvers/total_variation.cpp
  solvers/sirt_solver.cpp
  solvers/categorical_update.cpp
  solvers/categorical_update_offsets.cpp
  solvers/categorical_solver.cpp
  solvers/grid_refinement.cpp
  solvers/fbp_solver.cpp
  solvers/dart_solver.cpp
  solvers/baseline_support.cpp
  solvers/tvr_dart_objective.cpp
  solvers/tvr_dart_solver.cpp
  solvers/continuous_rounding_solver.cpp
  solvers/entropy_relaxation_solver.cpp
  solvers/gumbel_softmax_solver.cpp
  solvers/continuous_multilabeling_solver.cpp
  projector/masked_projector.cpp
  calibration/material_calibration.cpp)
target_include_directories(dxct_recon PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_recon PUBLIC dxct_geometry ${TORCH_LIBRARIES} TBB::tbb)
# sqrt without errno lets the element-wise kernels vectorize.
target_compile_options(dxct_recon PRIVATE $<$<COMPILE_LANGUAGE:CXX>:-fno-math-errno>)

if(DXCT_WITH_CUDA)
  target_sources(dxct_recon PRIVATE projector/cuda/ray_kernels.cu
                                    projector/cuda/cuda_ray_projector.cpp)
  target_compile_definitions(dxct_recon PUBLIC DXCT_WITH_CUDA=1)
  set_target_properties(dxct_recon PROPERTIES CUDA_ARCHITECTURES "70;80;90")
  target_compile_options(dxct_recon PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:--extended-lambda>)
elseif(DXCT_CUDA_COMPILE_CHECK)
  # No CUDA libtorch, but nvcc is here: compile the kernels anyway so that
  # they keep building (they are not linked into anything).
  add_library(dxct_cuda_kernels_check OBJECT projector/cuda/ray_kernels.cu)
  target_include_directories(dxct_cuda_kernels_check PRIVATE ${PROJECT_SOURCE_DIR})
  set_target_properties(dxct_cuda_kernels_check PROPERTIES CUDA_ARCHITECTURES "80")
  target_compile_options(dxct_cuda_kernels_check PRIVATE --extended-lambda)
endif()
