// The dxct commands for measured data (issue 5): import, calibrate and the
// HTC2022 benchmark, callable in-process like those in commands.h. Each
// throws std::exception with a message that names the problem.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "storage/import/nexus_import.h"

namespace dxct::apps {

// dxct import htc2022 FILE.mat --out SCAN: a challenge sinogram
// (CtDataFull / CtDataLimited) as a scan folder (docs/htc2022.md).
struct ImportHtc2022Command {
  std::filesystem::path input;
  std::filesystem::path out;
  std::optional<std::filesystem::path> truth;      // default: found by name
  bool no_truth = false;                           // do not look for one
  std::optional<std::filesystem::path> materials;  // default: built in
  bool beam_hardening = false;
  int64_t volume_size = 512;
};
void run_import_htc2022(const ImportHtc2022Command& command);

// dxct import nexus FILE.nxs --out SCAN: one frame (channel) of a CIL
// NEXUSDataWriter acquisition (the FIPS gel phantom) as a scan folder
// (docs/gel_phantom.md). With --reference (a CIL reconstruction such as
// FBP_pre_scan.nxs) the volume takes its grid and truth.tif is the
// reference thresholded at the materials' midpoints.
// The command's options are the importer's (storage/import/nexus_import.h).
using ImportNexusCommand = storage::NexusImportOptions;
void run_import_nexus(const ImportNexusCommand& command);

// dxct calibrate-image IMAGE.nxs --names a,b,c --out FILE.json: each
// material's mu as the mean of one component of a Gaussian mixture fitted
// (OpenCV's EM) to the values of a dense reconstruction inside a centred
// disc; also reports the BIC of 1..5 components (docs/gel_phantom.md).
struct CalibrateImageCommand {
  std::filesystem::path image;  // a CIL ImageData .nxs (FBP_pre_scan.nxs)
  std::vector<std::string> names;  // one per component, in increasing mu
  std::filesystem::path out;
  std::optional<double> radius_mm;  // default: the whole image
};
void run_calibrate_image(const CalibrateImageCommand& command);

// dxct montage --out FIG.png IMAGE...: panels side by side for figures
// (docs/gel_phantom.md): a uint8 TIFF is drawn as labels in the preview
// palette, a float TIFF in grey (0.5-99.5% quantile window), a PNG as it is;
// optional titles above the panels.
struct MontageCommand {
  std::vector<std::filesystem::path> inputs;
  std::filesystem::path out;
  std::vector<std::string> titles;  // empty or one per input
  int materials = 3;                // for the label palette
};
void run_montage(const MontageCommand& command);

// dxct calibrate SCAN... --out FILE.json: each material's mu by least
// squares from scans with a known segmentation (truth), optionally a
// beam-hardening polynomial fitted to the same scans (docs/calibration.md).
struct CalibrateCommand {
  std::vector<std::filesystem::path> scans;
  std::filesystem::path out;
  std::optional<int> beam_hardening_degree;  // fit tau_lin = sum c_k tau^k
  bool fit_all = false;  // also fit label 0 (default: held at its given mu)
  std::string projector = "auto";
};
void run_calibrate(const CalibrateCommand& command);

// dxct bench-htc2022 DIR --out OUT: the HTC2022 limited-angle benchmark.
// Training objects (htc2022_<id>_full.mat with their official
// segmentations): the full 721-view sinogram subsampled to each arc (0.5
// degree steps) from each start angle; test objects (htc2022_<id>_limited.mat):
// their official limited sinograms. Scores MCC against the official
// segmentation; writes OUT/results.csv, OUT/results.md and
// OUT/images/<object>_<arc>_<start>.png (segmentation | truth | errors).
struct BenchHtc2022Command {
  std::filesystem::path data;  // a folder with training/ and test/, or the files
  std::filesystem::path out;
  std::optional<std::filesystem::path> scene;      // default: built in (configs/htc2022.json)
  std::optional<std::filesystem::path> materials;  // default: built in
  std::vector<double> arcs;    // default 90 80 70 60 50 40 30 (quick: 90 60 30)
  std::vector<double> starts;  // default 0 90 180 270 (quick: 0)
  std::vector<std::string> objects;  // default every object found (quick: ta tb tc td)
  bool quick = false;
  bool no_test = false;  // skip the test objects' limited sinograms
  std::string method = "categorical";
  std::optional<int> iterations;
  std::optional<bool> beam_hardening;  // overrides the scene
  std::optional<bool> support;         // overrides the scene
  std::optional<double> rim_mm;        // overrides the scene's support.rim_mm
};
void run_bench_htc2022(const BenchHtc2022Command& command);

// dxct reconstruct-htc2022 FILE.mat --out DIR: segments one challenge
// sinogram (every view in the file, e.g. a CtDataLimited arc) with the
// HTC2022 scene, as a challenge entry would: DIR/labels.tif (uint8, 0 air,
// 1 acrylic, pixel-aligned with the official segmentations), labels.png,
// summary.json; with a segmentation (--truth, or found next to the file by
// the challenge's names) also its MCC and DIR/comparison.png.
struct ReconstructHtc2022Command {
  std::filesystem::path input;
  std::filesystem::path out;
  std::optional<std::filesystem::path> scene;      // default: built in (= configs/htc2022.json)
  std::optional<std::filesystem::path> materials;  // default: built in
  std::optional<std::filesystem::path> truth;      // default: found by name
  bool no_truth = false;
  std::string method = "categorical";
  int64_t volume_size = 512;
};
void run_reconstruct_htc2022(const ReconstructHtc2022Command& command);

}  // namespace dxct::apps
