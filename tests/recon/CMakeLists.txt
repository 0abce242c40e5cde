dxct_add_test(dxct_recon_tests
  SOURCES test_projector.cpp test_geometry.cpp test_simplex.cpp
          test_total_variation.cpp test_categorical_solver.cpp
          test_fbp_solver.cpp test_categorical_update.cpp test_metrics.cpp
          test_differentiable_projection.cpp test_categorical_variants.cpp
          test_numerical_stability.cpp test_dart_solver.cpp
          test_tvr_dart_solver.cpp test_design_space_baselines.cpp
          test_categorical_offsets.cpp test_label_grid.cpp test_grid_refinement.cpp
  LIBS dxct_recon)
# Measured-data support (issue 5): MCC, disc support, masked projector,
# material calibration.
dxct_add_test(dxct_real_data_recon_tests
  SOURCES test_mcc.cpp test_disc_support.cpp test_masked_projector.cpp test_material_calibration.cpp
  LIBS dxct_recon)
