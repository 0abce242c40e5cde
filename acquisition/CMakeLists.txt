# Synthetic sources: phantoms and angle sets (plain C++).
add_library(dxct_simulation simulation/phantom.cpp simulation/angles.cpp)
target_include_directories(dxct_simulation PUBLIC ${PROJECT_SOURCE_DIR})

# Wire protocol codec for live scans (docs/protocol.md): messages, encoder
# and incremental decoder; no networking. CRC-32 from zlib (~5 GB/s, where
# Boost.CRC's table loop gives ~0.3 GB/s, too close to the 200 MB/s ingest
# target).
find_package(ZLIB REQUIRED)
add_library(dxct_protocol protocol/protocol_error.cpp protocol/wire.cpp
  protocol/messages.cpp protocol/decoder.cpp)
target_include_directories(dxct_protocol PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_protocol PRIVATE ZLIB::ZLIB
  nlohmann_json::nlohmann_json)
