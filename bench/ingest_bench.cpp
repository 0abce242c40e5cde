// Live ingest throughput: a TcpSender streams 1024 x 1024 uint16 frames over
// loopback to a TcpServer whose sink records them in a ScanStore (each frame
// a TIFF, written atomically and synced before its ACK). Prints MB/s of
// pixel data acknowledged and checks that every frame was stored. With
// --pipeline the live pipeline is attached as in `dxct live` (dark/flat,
// -log and refinement rounds of a 64^3 volume behind the store): it cannot
// keep up with 1024^2 frames, and the frames it defers to the store are
// counted. --bin B bins the views B x B for the refinement (the config's
// preprocessing.bin; default auto, which takes 8 here: 0.2 mm pixels
// magnified 1.6x against 1 mm voxels), the stored frames stay 1024^2.
//
//   build/bench/dxct_ingest_bench [FRAMES] [FOLDER] [--pipeline] [--bin B|auto]
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "acquisition/tcp/tcp_sender.h"
#include "acquisition/tcp/tcp_server.h"
#include "pipeline/live_pipeline.h"
#include "pipeline/store_sink.h"

namespace protocol = dxct::acquisition::protocol;

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  const bool with_pipeline = std::find(args.begin(), args.end(), "--pipeline") != args.end();
  args.erase(std::remove(args.begin(), args.end(), "--pipeline"), args.end());
  int bin = dxct::preprocessing::kAutoBin;
  if (const auto it = std::find(args.begin(), args.end(), "--bin"); it != args.end()) {
    if (it + 1 == args.end()) {
      std::fprintf(stderr, "--bin needs a factor or auto, e.g. --bin 8\n");
      return 2;
    }
    if (*(it + 1) != "auto") {
      bin = std::atoi((it + 1)->c_str());
      if (bin < 1 || bin > 64) {
        std::fprintf(stderr, "--bin must be auto or a factor in [1, 64], got %s\n", (it + 1)->c_str());
        return 2;
      }
    }
    args.erase(it, it + 2);
  }
  const int frames = args.size() > 0 ? std::stoi(args[0]) : 200;
  const std::filesystem::path folder =
      args.size() > 1 ? std::filesystem::path(args[1])
                      : std::filesystem::temp_directory_path() / "dxct_ingest_bench";
  std::filesystem::remove_all(folder);
  const int n = 1024;
  const nlohmann::json header{
      {"geometry",
       {{"type", "cone3d"},
        {"detector", {{"rows", n}, {"cols", n}, {"spacing_mm", 0.2}}},
        {"source_origin_mm", 500.0},
        {"origin_detector_mm", 300.0}}},
      {"volume", {{"shape", {64, 64, 64}}, {"voxel_mm", 1.0}}},
      {"materials", {{{"name", "air"}, {"mu_per_mm", 0.0}}, {{"name", "al"}, {"mu_per_mm", 0.05}}}},
      {"data", {{"kind", "intensity"}}}};
  std::vector<protocol::Message> messages{protocol::ScanHeaderMessage{header.dump()}};
  auto frame = [&](protocol::FrameKind kind, uint32_t index, uint16_t level) {
    protocol::FrameMessage f;
    f.kind = kind;
    f.index = index;
    f.rows = f.cols = n;
    f.dtype = protocol::PixelType::uint16;
    f.pixels.resize(static_cast<size_t>(n) * n * 2);
    for (size_t i = 0; i < f.pixels.size() / 2; ++i) {
      const uint16_t v = static_cast<uint16_t>(level + (i * 7 + index) % 1000);
      std::memcpy(f.pixels.data() + 2 * i, &v, 2);
    }
    if (kind == protocol::FrameKind::projection) f.angle_rad = 0.01 * index;
    return f;
  };
  messages.push_back(frame(protocol::FrameKind::dark, 0, 100));
  messages.push_back(frame(protocol::FrameKind::flat, 0, 50000));
  for (int p = 0; p < frames; ++p) messages.push_back(frame(protocol::FrameKind::projection, p, 20000));
  messages.push_back(protocol::EndOfScanMessage{static_cast<uint32_t>(frames), 1, 1});

  dxct::pipeline::LivePipelineOptions po;
  po.refiner.round_iterations = 5;
  po.window.bin = bin;
  std::atomic<int> rounds{0};
  std::unique_ptr<dxct::pipeline::LivePipeline> pipeline;
  if (with_pipeline) {
    pipeline = std::make_unique<dxct::pipeline::LivePipeline>(po, [&](const dxct::pipeline::RoundResult&) { ++rounds; });
  }
  dxct::pipeline::ScanStoreSink sink(folder / "scan", pipeline.get());
  dxct::acquisition::tcp::TcpServer server(sink, {});
  server.start();
  dxct::acquisition::tcp::TcpSender sender("127.0.0.1", server.port());
  const auto t0 = std::chrono::steady_clock::now();
  const auto report = sender.send_all(messages);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  server.stop();
  if (pipeline) {
    const auto st = pipeline->status();
    const int taken = pipeline->window().bin;
    pipeline->stop();
    std::printf(
        "pipeline attached (views binned %dx%d%s): %lld views prepared, %lld frames deferred to the store, "
        "%d rounds by the end\n",
        taken, taken, bin == dxct::preprocessing::kAutoBin ? ", auto" : "", static_cast<long long>(st.views_prepared),
        static_cast<long long>(st.frames_deferred), rounds.load());
  }
  const double mb = static_cast<double>(frames + 2) * n * n * 2 / 1e6;
  const bool complete = sink.projections_stored() == frames;
  std::printf("frames %d (1024x1024 uint16), %.1f MB in %.2f s: %.1f MB/s acknowledged, stored %lld/%d%s\n",
              frames + 2, mb, seconds, mb / seconds, static_cast<long long>(sink.projections_stored()), frames,
              complete ? "" : "  FRAMES MISSING");
  (void)report;
  std::filesystem::remove_all(folder);
  return complete ? 0 : 1;
}
