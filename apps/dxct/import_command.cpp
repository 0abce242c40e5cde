#include <spdlog/spdlog.h>

#include "apps/dxct/real_data_commands.h"
#include "storage/import/htc2022_import.h"
#include "storage/import/nexus_import.h"

namespace dxct::apps {

void run_import_htc2022(const ImportHtc2022Command& c) {
  storage::Htc2022ImportOptions o;
  o.input = c.input;
  o.out = c.out;
  o.truth = c.truth;
  o.find_truth = !c.no_truth;
  o.materials = c.materials;
  o.beam_hardening = c.beam_hardening;
  o.volume_size = c.volume_size;
  const auto r = storage::import_htc2022(o);
  const auto& h = r.header;
  spdlog::info("{}: {} fan2d projections of {} detector bins, volume {} x {} of {:.5f} mm, {} materials",
               c.input.string(), h.geometry.projection_count(), h.geometry.cols, h.volume.ny,
               h.volume.nx, h.volume.vx_mm, h.materials.size());
  if (r.negative_values > 0) {
    spdlog::info("{} optical depths below 0 (noise around the empty beam) kept as they are",
                 r.negative_values);
  }
  if (r.truth) {
    spdlog::info("truth: {}", r.truth->string());
  } else {
    spdlog::info("no official segmentation found next to the input (give one with --truth)");
  }
  spdlog::info("wrote {}", (c.out / "scan.json").string());
}

void run_import_nexus(const ImportNexusCommand& c) {
  const auto r = storage::import_nexus(c);
  const auto& h = r.header;
  spdlog::info("{}: frame {} of {}, {} {} projections of {} detector bins, volume {} x {} of {:.5f} mm, {} materials",
               c.input.string(), c.frame, r.channels, h.geometry.projection_count(),
               recon::to_string(h.geometry.type), h.geometry.cols, h.volume.ny, h.volume.nx, h.volume.vx_mm,
               h.materials.size());
  if (r.negative_values > 0) {
    spdlog::info("{} optical depths below 0 (noise around the empty beam) kept as they are", r.negative_values);
  }
  if (c.reference) spdlog::info("reference: {} (grid, reference.tif, truth.tif at the mu midpoints)", c.reference->string());
  spdlog::info("wrote {}", (c.out / "scan.json").string());
}

}  // namespace dxct::apps
