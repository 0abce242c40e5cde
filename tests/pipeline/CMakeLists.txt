dxct_add_test(dxct_pipeline_tests
  SOURCES test_view_preprocessor.cpp test_live_refiner.cpp test_live_pipeline.cpp test_store_sink.cpp
  LIBS dxct_pipeline)
