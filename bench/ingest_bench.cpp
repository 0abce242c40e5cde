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
// --subrays S models each binned pixel by S x S rays (preprocessing.subrays;
// default bin: as many as the bin factor, at most 4).
// --vectors sends each projection's geometry vector instead of its angle
// (scan.json then lists vectors). The frames are made and sent 100 at a
// time (one connection each), so a scan of thousands of frames fits in
// memory.
//
//   build/bench/dxct_ingest_bench [FRAMES] [FOLDER] [--pipeline] [--bin B|auto] [--subrays S|bin] [--vectors]
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "acquisition/tcp/tcp_sender.h"
#include "acquisition/tcp/tcp_server.h"
#include "pipeline/live_pipeline.h"
#include "pipeline/store_sink.h"
#include "recon/geometry/geometry.h"

namespace protocol = dxct::acquisition::protocol;

namespace {

// Removes `flag VALUE` from args: VALUE is `keyword` (out = keyword_value) or
// a count in [1, max]; absent, out = keyword_value. False (with a message)
// on a missing or bad value.
bool take_option(std::vector<std::string>& args, const char* flag, const char* keyword, int keyword_value, int max,
                 int& out) {
  out = keyword_value;
  const auto it = std::find(args.begin(), args.end(), flag);
  if (it == args.end()) return true;
  if (it + 1 == args.end()) {
    std::fprintf(stderr, "%s needs a count or %s\n", flag, keyword);
    return false;
  }
  if (*(it + 1) != keyword) {
    out = std::atoi((it + 1)->c_str());
    if (out < 1 || out > max) {
      std::fprintf(stderr, "%s must be %s or a count in [1, %d], got %s\n", flag, keyword, max, (it + 1)->c_str());
      return false;
    }
  }
  args.erase(it, it + 2);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  const bool with_pipeline = std::find(args.begin(), args.end(), "--pipeline") != args.end();
  args.erase(std::remove(args.begin(), args.end(), "--pipeline"), args.end());
  const bool with_vectors = std::find(args.begin(), args.end(), "--vectors") != args.end();
  args.erase(std::remove(args.begin(), args.end(), "--vectors"), args.end());
  int bin = 0, subrays = 0;
  if (!take_option(args, "--bin", "auto", dxct::preprocessing::kAutoBin, 64, bin) ||
      !take_option(args, "--subrays", "bin", dxct::preprocessing::kSubraysPerBin, dxct::recon::kMaxSubrays, subrays)) {
    return 2;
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
    if (kind == protocol::FrameKind::projection) {
      const double a = 0.01 * index;
      if (with_vectors) {  // the header's cone geometry at that angle
        dxct::recon::CircularGeometry c;
        c.type = dxct::recon::GeometryType::cone3d;
        c.rows = c.cols = n;
        c.spacing_u_mm = c.spacing_v_mm = 0.2;
        c.source_origin_mm = 500;
        c.origin_detector_mm = 300;
        c.angles_rad = {a};
        f.geometry_vector = dxct::recon::expand(c).vectors.front();
      } else {
        f.angle_rad = a;
      }
    }
    return f;
  };
  // Scan messages [first, last) of the projections, a chunk of the scan.
  constexpr int kChunk = 100;
  auto chunk = [&](int first) {
    std::vector<protocol::Message> messages{protocol::ScanHeaderMessage{header.dump()}};
    if (first == 0) {
      messages.push_back(frame(protocol::FrameKind::dark, 0, 100));
      messages.push_back(frame(protocol::FrameKind::flat, 0, 50000));
    }
    for (int p = first; p < std::min(frames, first + kChunk); ++p) {
      messages.push_back(frame(protocol::FrameKind::projection, p, 20000));
    }
    if (first + kChunk >= frames) messages.push_back(protocol::EndOfScanMessage{static_cast<uint32_t>(frames), 1, 1});
    return messages;
  };

  dxct::pipeline::LivePipelineOptions po;
  po.refiner.round_iterations = 5;
  po.refiner.refinement.automatic = false;  // ingestion is measured, not the final round's 2x grid
  po.window.bin = bin;
  po.window.subrays = subrays;
  std::atomic<int> rounds{0};
  std::unique_ptr<dxct::pipeline::LivePipeline> pipeline;
  if (with_pipeline) {
    pipeline = std::make_unique<dxct::pipeline::LivePipeline>(po, [&](const dxct::pipeline::RoundResult&) { ++rounds; });
  }
  dxct::pipeline::ScanStoreSink sink(folder / "scan", pipeline.get());
  dxct::acquisition::tcp::TcpServer server(sink, {});
  server.start();
  dxct::acquisition::tcp::TcpSender sender("127.0.0.1", server.port());
  // Frames are made before each chunk's clock starts: only sending counts.
  double seconds = 0;
  for (int first = 0; first < frames; first += kChunk) {
    const std::vector<protocol::Message> messages = chunk(first);
    const auto t0 = std::chrono::steady_clock::now();
    sender.send_all(messages);
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  server.stop();
  if (pipeline) {
    const auto st = pipeline->status();
    const int taken = pipeline->window().bin;
    pipeline->stop();
    std::printf(
        "pipeline attached (views binned %dx%d%s, %d sub-rays per side): %lld views prepared, %lld frames deferred "
        "to the store, %d rounds by the end\n",
        taken, taken, bin == dxct::preprocessing::kAutoBin ? ", auto" : "",
        dxct::preprocessing::resolved_subrays(pipeline->window()), static_cast<long long>(st.views_prepared),
        static_cast<long long>(st.frames_deferred), rounds.load());
  }
  const double mb = static_cast<double>(frames + 2) * n * n * 2 / 1e6;
  const bool complete = sink.projections_stored() == frames;
  std::printf("frames %d (1024x1024 uint16, %s), %.1f MB in %.2f s: %.1f MB/s acknowledged, stored %lld/%d%s\n",
              frames + 2, with_vectors ? "vectors" : "angles", mb, seconds, mb / seconds,
              static_cast<long long>(sink.projections_stored()), frames, complete ? "" : "  FRAMES MISSING");
  std::filesystem::remove_all(folder);
  return complete ? 0 : 1;
}
