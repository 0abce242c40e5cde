# Synthetic sources: phantoms and angle sets (plain C++).
add_library(dxct_simulation simulation/phantom.cpp simulation/angles.cpp)
target_link_libraries(dxct_simulation PUBLIC dxct_geometry)
target_include_directories(dxct_simulation PUBLIC ${PROJECT_SOURCE_DIR})

# Wire protocol codec for live scans (docs/protocol.md): messages, encoder
# and incremental decoder; no networking. CRC-32 from Intel's ISA-L
# (crc32_gzip_refl, the same CRC as zlib's; it picks its carry-less multiply
# kernels at run time). The sender and the server each check every byte: on
# loopback zlib's CRC took 11% of dxct_ingest_bench's CPU (perf), and ISA-L
# took 0.5 s of user time off its 200 frames (docs/live.md, "Measurements").
# Boost.CRC's byte-table loop is slower than either.
find_package(PkgConfig REQUIRED)
pkg_check_modules(ISAL REQUIRED IMPORTED_TARGET libisal)
add_library(dxct_protocol protocol/protocol_error.cpp protocol/wire.cpp
  protocol/messages.cpp protocol/decoder.cpp)
target_include_directories(dxct_protocol PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_protocol PRIVATE PkgConfig::ISAL
  nlohmann_json::nlohmann_json)

# TCP transport of the live pipeline (docs/protocol.md): the server that
# hands decoded messages to a MessageSink, and the sender used by replay and
# the virtual scanner. Boost.Asio (header-only) stays out of the headers.
find_package(Boost REQUIRED)
add_library(dxct_tcp tcp/tcp_server.cpp tcp/tcp_sender.cpp
  tcp/memory_sink.cpp tcp/tcp_error_message.cpp tcp/tcp_log.cpp)
target_include_directories(dxct_tcp PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_tcp PUBLIC dxct_protocol Threads::Threads
  PRIVATE Boost::headers spdlog::spdlog)

# Replay source: a recorded scan folder as protocol messages (dxct replay).
add_library(dxct_replay replay/scan_messages.cpp)
target_include_directories(dxct_replay PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dxct_replay PUBLIC dxct_protocol dxct_storage nlohmann_json::nlohmann_json)
