// Cost of listing one more projection in a long live recording: the scan
// store rewrites scan.json (atomically, synced) for every batch of frames,
// so its size grows with the scan. A circular scan's frames come with angles
// and scan.json lists angles_rad (one number per projection); frames with
// their own geometry vectors list 12 numbers each.
//
//   build/bench/dxct_storage_bench [--benchmark_filter=...]
#include <filesystem>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>
#include <nlohmann/json.hpp>

#include "recon/geometry/geometry.h"
#include "storage/scan_store.h"

namespace {

namespace fs = std::filesystem;
using dxct::storage::ScanStore;

constexpr int kDetector = 4;  // tiny frames: the listing is what is timed

std::string header(bool circular) {
  nlohmann::json detector{{"rows", kDetector}, {"cols", kDetector}};
  if (circular) detector["spacing_mm"] = 0.5;
  nlohmann::json geometry{{"type", "cone3d"}, {"detector", detector}};
  if (circular) {
    geometry["source_origin_mm"] = 500.0;
    geometry["origin_detector_mm"] = 300.0;
  }
  return nlohmann::json{{"geometry", geometry},
                        {"volume", {{"shape", {8, 8, 8}}, {"voxel_mm", 1.0}}},
                        {"materials", {{{"name", "air"}, {"mu_per_mm", 0.0}}, {{"name", "al"}, {"mu_per_mm", 0.05}}}},
                        {"data", {{"kind", "log"}}}}
      .dump();
}

// Frame p's angle, or its vector (the header's circular geometry at that
// angle).
double angle_of(int64_t p) { return 0.001745329251994 * static_cast<double>(p); }
dxct::recon::ProjectionVector vector_of(int64_t p) {
  dxct::recon::CircularGeometry c;
  c.type = dxct::recon::GeometryType::cone3d;
  c.rows = c.cols = kDetector;
  c.spacing_u_mm = c.spacing_v_mm = 0.5;
  c.source_origin_mm = 500;
  c.origin_detector_mm = 300;
  c.angles_rad = {angle_of(p)};
  return dxct::recon::expand(c).vectors.front();
}

// A store holding `state.range(0)` projections (listed in one batch); each
// iteration stores one more through begin / write_pending / finish, as a
// writer of the live pipeline does.
void list_one_more(benchmark::State& state, bool circular) {
  const fs::path folder = fs::temp_directory_path() / ("dxct_storage_bench_" + std::to_string(circular));
  fs::remove_all(folder);
  const cv::Mat pixels(kDetector, kDetector, CV_32F, cv::Scalar(0.5));
  {
    ScanStore store(folder, header(circular));
    std::vector<ScanStore::PendingProjection> batch;
    for (int64_t p = 0; p < state.range(0); ++p) {
      auto pending = circular ? store.begin_projection(p, angle_of(p), std::nullopt, pixels)
                              : store.begin_projection(p, std::nullopt, vector_of(p), pixels);
      ScanStore::write_pending(*pending, pixels);
      batch.push_back(*pending);
    }
    store.finish_projections(batch);
    int64_t p = state.range(0);
    for (auto _ : state) {
      auto pending = circular ? store.begin_projection(p, angle_of(p), std::nullopt, pixels)
                              : store.begin_projection(p, std::nullopt, vector_of(p), pixels);
      ScanStore::write_pending(*pending, pixels);
      store.finish_projection(*pending);
      ++p;
    }
  }
  state.counters["scan_json_bytes"] = static_cast<double>(fs::file_size(folder / "scan.json"));
  fs::remove_all(folder);
}

void BM_ListingByAngle(benchmark::State& state) { list_one_more(state, true); }
void BM_ListingByVector(benchmark::State& state) { list_one_more(state, false); }

}  // namespace

BENCHMARK(BM_ListingByAngle)->Arg(360)->Arg(3600)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ListingByVector)->Arg(360)->Arg(3600)->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
