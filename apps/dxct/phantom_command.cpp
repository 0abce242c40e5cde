#include <cmath>
#include <fstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "acquisition/simulation/angles.h"
#include "acquisition/simulation/phantom.h"
#include "apps/dxct/commands.h"
#include "apps/dxct/option_checks.h"
#include "apps/dxct/outputs.h"
#include "storage/atomic_file.h"
#include "storage/scan_folder.h"

namespace dxct::apps {

void run_phantom(const PhantomCommand& c) {
  if (c.size < acquisition::kMinPhantomSize) {
    throw std::invalid_argument("--size must be at least " + std::to_string(acquisition::kMinPhantomSize));
  }
  if (c.dims != 2 && c.dims != 3) throw std::invalid_argument("--dims must be 2 or 3");
  if (c.supersample < 1) throw std::invalid_argument("--supersample must be >= 1");
  check_phantom_materials(c.materials, "--materials");
  check_feature_scale(c.feature_scale, "--feature-scale");
  if (c.views < 1) throw std::invalid_argument("--views must be >= 1");
  if (!(c.mu_max_per_mm > 0 && std::isfinite(c.mu_max_per_mm))) {
    throw std::invalid_argument("--mu-max must be a finite number > 0 (1/mm)");
  }
  if (!(c.voxel_mm > 0 && std::isfinite(c.voxel_mm))) {
    throw std::invalid_argument("--voxel-mm must be a finite number > 0 (mm)");
  }
  if (c.detector_cols < 0 || c.detector_rows < 0) {
    throw std::invalid_argument("--detector-cols and --detector-rows must be >= 1 (leave them out for 1.5 x --size)");
  }
  if (c.dims == 2 && c.detector_rows > 0) {
    throw std::invalid_argument("--detector-rows is for 3D phantoms; a 2D detector has one row");
  }
  const recon::GeometryType type = recon::parse_geometry_type(c.geometry);
  if (recon::is_2d(type) != (c.dims == 2)) {
    throw std::invalid_argument("--geometry " + c.geometry + " does not fit --dims " +
                                std::to_string(c.dims) +
                                "; use parallel2d/fan2d with 2 and parallel3d/cone3d with 3");
  }
  std::vector<double> angles;
  if (c.angles == "golden") {
    angles = acquisition::golden_ratio_angles(c.views);
  } else if (c.angles == "arc") {
    if (!(c.arc_deg > 0 && c.arc_deg <= 360)) throw std::invalid_argument("--arc-deg must be in (0, 360]");
    angles = acquisition::uniform_arc_angles(c.views, c.arc_deg * M_PI / 180.0);
  } else {
    throw std::invalid_argument("unknown angle set '" + c.angles + "'; use one of: golden, arc");
  }

  acquisition::PhantomOptions po;
  po.kind = acquisition::parse_pattern_kind(c.kind);
  po.size = c.size;
  po.materials = c.materials;
  po.seed = c.seed;
  po.supersample = c.supersample;
  po.feature_scale = c.feature_scale;
  const std::vector<uint8_t> labels =
      c.dims == 2 ? acquisition::make_phantom_2d(po) : acquisition::make_phantom_3d(po);

  // The template scan: the reconstruction grid (size^dims voxels of
  // voxel_mm), a detector 1.5x as wide as the grid, evenly spaced materials.
  storage::ScanHeader h;
  h.volume.nx = h.volume.ny = c.size;
  h.volume.nz = c.dims == 3 ? c.size : 1;
  h.volume.vx_mm = h.volume.vy_mm = h.volume.vz_mm = c.voxel_mm;
  recon::CircularGeometry cg;
  cg.type = type;
  cg.angles_rad = angles;
  cg.cols = c.detector_cols > 0 ? c.detector_cols : (3 * c.size + 1) / 2;
  cg.rows = c.dims == 3 ? (c.detector_rows > 0 ? c.detector_rows : (3 * c.size + 1) / 2) : 1;
  // Divergent beams: source at 4 grid widths, detector at 2; pixel pitch so
  // that the magnified grid fits the detector.
  cg.source_origin_mm = 4.0 * c.size * c.voxel_mm;
  cg.origin_detector_mm = 2.0 * c.size * c.voxel_mm;
  const double magnification =
      recon::is_parallel(type) ? 1.0 : (cg.source_origin_mm + cg.origin_detector_mm) / cg.source_origin_mm;
  cg.spacing_u_mm = cg.spacing_v_mm = c.voxel_mm * magnification;
  h.geometry = recon::expand(cg);
  for (int k = 0; k < c.materials; ++k) {
    h.materials.push_back({k == 0 ? "air" : "material" + std::to_string(k),
                           c.mu_max_per_mm * k / (c.materials - 1)});
  }
  h.data_kind = "log";
  h.projections = "projections.tif";

  // The template must be a scan header that dxct reads back.
  storage::parse_scan_header(storage::to_json(h));
  check_output_folder(c.out);
  // A phantom's folder holds a template scan.json without data; one with
  // data is a scan (a simulated or measured one), which must not lose its header.
  if (std::ifstream existing{c.out / "scan.json"}) {
    const nlohmann::json old = nlohmann::json::parse(existing, nullptr, false);
    if (old.is_object() && old.contains("data")) {
      throw std::invalid_argument("--out '" + c.out.string() + "' holds a scan (its scan.json lists data); write "
                                  "the phantom into another folder");
    }
  }
  std::filesystem::create_directories(c.out);
  recon::VolumeGeometry fine = h.volume;
  fine.nx *= c.supersample;
  fine.ny *= c.supersample;
  if (c.dims == 3) fine.nz *= c.supersample;
  write_labels_tiff(c.out / "labels.tif", labels, fine);
  nlohmann::json j = storage::to_json(h);
  j.erase("data");
  storage::write_text_atomic(c.out / "scan.json", j.dump(2) + "\n");
  write_label_previews(c.out, labels, fine, c.materials);
  spdlog::info("phantom {} ({}D, {} materials, seed {}) and template scan written to {}", c.kind,
               c.dims, c.materials, c.seed, c.out.string());
}

}  // namespace dxct::apps
