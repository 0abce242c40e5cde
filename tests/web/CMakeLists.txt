find_package(Boost REQUIRED)
# The server's routes, read with a Beast client.
dxct_add_test(test_monitor_server
  SOURCES test_monitor_server.cpp
  LIBS dxct_web Boost::headers ${OpenCV_LIBS} nlohmann_json::nlohmann_json)
# The page in Debian's headless chromium (the `chromium` package).
dxct_add_test(test_monitor_browser
  SOURCES test_monitor_browser.cpp
  LIBS dxct_web ${OpenCV_LIBS})
