add_subdirectory(dxct)
