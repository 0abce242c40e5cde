// dxct: discrete X-ray CT reconstruction. Subcommands: phantom, simulate,
// reconstruct, live, replay, scanner, import, calibrate(-image), bench, tune.
// Errors print one line naming the problem and exit with 2.
#include <exception>
#include <new>
#include <iostream>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/commands.h"
#include "apps/dxct/real_data_commands.h"

int main(int argc, char** argv) {
  using namespace dxct::apps;
  CLI::App app{"dxct: discrete X-ray CT reconstruction with categorical material distributions"};
  app.require_subcommand(1);
  bool verbose = false;
  app.add_flag("-v,--verbose", verbose, "debug logging");

  PhantomCommand ph;
  auto* phantom = app.add_subcommand("phantom", "write a benchmark phantom and a template scan");
  phantom->add_option("--out", ph.out, "output folder (labels.tif, scan.json template)")->required();
  phantom->add_option("--kind", ph.kind, "pattern: rings, spokes, holes, lattice, turbine, mixed");
  phantom->add_option("--size", ph.size, "grid size in voxels per side");
  phantom->add_option("--materials", ph.materials, "number of materials, 2 to 16 (evenly spaced mu)");
  phantom->add_option("--dims", ph.dims, "2 or 3 (3D: the 2D pattern rotated about z)");
  phantom->add_option("--seed", ph.seed, "random seed of the pattern");
  phantom->add_option("--supersample", ph.supersample, "phantom this many times finer than the grid");
  phantom->add_option("--feature-scale", ph.feature_scale, "1 to 4; > 1: coarser features (scale factor)");
  phantom->add_option("--geometry", ph.geometry, "parallel2d, fan2d, parallel3d, cone3d");
  phantom->add_option("--views", ph.views, "number of projections");
  phantom->add_option("--angles", ph.angles, "golden (golden ratio over 360 deg) or arc (uniform)");
  phantom->add_option("--arc-deg", ph.arc_deg, "arc of --angles arc, degrees");
  phantom->add_option("--detector-cols", ph.detector_cols, "detector columns (default 1.5 x size)");
  phantom->add_option("--detector-rows", ph.detector_rows, "detector rows, 3D (default 1.5 x size)");
  phantom->add_option("--mu-max", ph.mu_max_per_mm, "largest attenuation, 1/mm");
  phantom->add_option("--voxel-mm", ph.voxel_mm, "voxel size, mm");

  SimulateCommand sim;
  auto* simulate = app.add_subcommand("simulate", "render a phantom through the forward model");
  simulate->add_option("--like", sim.like, "template scan folder or scan.json")->required();
  simulate->add_option("--phantom", sim.phantom, "uint8 label TIFF")->required();
  simulate->add_option("--out", sim.out, "scan folder to write")->required();
  simulate->add_option("--photons", sim.photons, "photons per detector pixel (Poisson noise)");
  simulate->add_option("--seed", sim.seed, "noise seed");

  ReconstructCommand rc;
  bool no_progress = false;
  auto* reconstruct = app.add_subcommand("reconstruct", "reconstruct a scan folder");
  reconstruct->add_option("scan", rc.scan, "scan folder")->required();
  reconstruct->add_option("--out", rc.out, "output folder")->required();
  reconstruct->add_option("--method", rc.method,
                          "categorical (default), sirt, dart, tvr-dart, fbp, continuous-rounding, "
                          "entropy-relaxation, gumbel-softmax, multilabeling");
  reconstruct->add_option("--iterations", rc.iterations,
                           "iterations on the scan's grid (overrides the config; a finer grid, --refine, "
                           "adds up to refinement.iterations of its own)");
  reconstruct->add_option("--config", rc.config, "JSON config (see configs/default.json)");
  reconstruct->add_option("--projector", rc.projector, "auto, ray, matrix, cuda");
  std::optional<std::string> refine_text;
  reconstruct->add_option("--refine", refine_text,
                          "N: reconstruct on a grid N times finer per axis, labels by block majority "
                          "(for objects finer than the grid; about N^2 (2D) / N^3 (3D) times the time); "
                          "auto: the categorical method tries 2 and keeps it only when it fits the "
                          "data far better (default 1, the scan's grid)");
  reconstruct->add_flag("--no-progress", no_progress, "no progress bar");

  LiveCommand live_cmd;
  bool live_no_progress = false;
  auto* live = app.add_subcommand("live", "serve scans over TCP, record and reconstruct them");
  live->add_option("--listen", live_cmd.listen, "HOST:PORT to listen on (default 127.0.0.1:5530)");
  live->add_option("--out", live_cmd.out, "output folder (scan/, rounds/, final/, checkpoint/)")->required();
  live->add_option("--config", live_cmd.config, "JSON config for the reconstruction");
  live->add_flag("--once", live_cmd.once, "exit after the first scan's final result is written");
  live->add_flag("--no-progress", live_no_progress, "no progress bar");
  live->add_option("--timeout", live_cmd.timeout_s, "seconds to wait for a scan to end (default: forever); the final round after the end is not cut short");
  live->add_option("--truth", live_cmd.truth, "uint8 label TIFF: score every round (accuracy in summary.json)");
  live->add_option("--monitor", live_cmd.monitor, "HOST:PORT of the web monitor (docs/monitor.md)");

  ReplayCommand replay_cmd;
  auto* replay = app.add_subcommand("replay", "send a recorded scan folder to a dxct live server");
  replay->add_option("scan", replay_cmd.scan, "scan folder")->required();
  replay->add_option("--to", replay_cmd.to, "HOST:PORT of the server")->required();
  replay->add_option("--fps", replay_cmd.fps, "frames per second (default: as fast as possible)");
  const char* retry_help = "seconds to go on reconnecting without a new ACK once connected, e.g. while dxct live restarts (default 120)";
  replay->add_option("--retry-for", replay_cmd.retry_for_s, retry_help);

  ScannerCommand scanner_cmd;
  auto* scanner = app.add_subcommand("scanner", "virtual scanner: render a phantom and stream it to dxct live");
  scanner->add_option("--like", scanner_cmd.like, "template scan folder or scan.json (geometry)")->required();
  scanner->add_option("--phantom", scanner_cmd.phantom, "uint8 label TIFF (dxct phantom writes one)")->required();
  scanner->add_option("--to", scanner_cmd.to, "HOST:PORT of the server")->required();
  scanner->add_option("--fps", scanner_cmd.fps, "frames per second (default: as fast as possible)");
  scanner->add_option("--retry-for", scanner_cmd.retry_for_s, retry_help);
  scanner->add_option("--photons", scanner_cmd.photons, "photons per detector pixel (Poisson noise)");
  scanner->add_option("--seed", scanner_cmd.seed, "noise seed");

  ImportHtc2022Command import_htc;
  auto* import_cmd = app.add_subcommand("import", "import measured data as a scan folder");
  import_cmd->require_subcommand(1);
  auto* import_htc2022 =
      import_cmd->add_subcommand("htc2022", "HTC2022 .mat (CtDataFull / CtDataLimited) as a scan folder");
  import_htc2022->add_option("file", import_htc.input, "htc2022_*_full.mat or *_limited.mat")->required();
  import_htc2022->add_option("--out", import_htc.out, "scan folder to write")->required();
  import_htc2022->add_option("--truth", import_htc.truth, "segmentation .mat (default: found by name)");
  import_htc2022->add_flag("--no-truth", import_htc.no_truth, "do not look for a segmentation");
  import_htc2022->add_option("--materials", import_htc.materials,
                             "materials JSON (default: built in = configs/materials/htc2022.json)");
  import_htc2022->add_flag("--beam-hardening", import_htc.beam_hardening,
                           "apply the materials file's beam-hardening linearization");
  import_htc2022->add_option("--volume", import_htc.volume_size, "grid size (default 512, the official grid)");

  ImportNexusCommand import_nx;
  auto* import_nexus =
      import_cmd->add_subcommand("nexus", "CIL NeXus/HDF5 acquisition (e.g. the FIPS gel phantom) as a scan folder");
  import_nexus->add_option("file", import_nx.input, "a CIL NEXUSDataWriter .nxs file (data_72.nxs)")->required();
  import_nexus->add_option("--out", import_nx.out, "scan folder to write")->required();
  import_nexus->add_option("--frame", import_nx.frame, "channel (time frame) to import (default 0)");
  import_nexus->add_option("--materials", import_nx.materials,
                           "materials JSON (default: built in = configs/materials/gel_phantom.json)");
  import_nexus->add_option("--reference", import_nx.reference,
                           "a CIL reconstruction .nxs (FBP_pre_scan.nxs): its grid, reference.tif, truth.tif");
  import_nexus->add_option("--volume", import_nx.volume_size, "grid size without --reference (default 256)");
  import_nexus->add_option("--voxel-mm", import_nx.voxel_mm,
                           "voxel size without --reference (default: pixel size / magnification)");

  CalibrateImageCommand calibrate_image_cmd;
  auto* calibrate_image = app.add_subcommand(
      "calibrate-image", "estimate materials' mu from a dense reconstruction (Gaussian mixture of its values)");
  calibrate_image->add_option("image", calibrate_image_cmd.image, "a CIL ImageData .nxs (FBP_pre_scan.nxs)")->required();
  calibrate_image->add_option("--names", calibrate_image_cmd.names, "material names in increasing mu")->required();
  calibrate_image->add_option("--out", calibrate_image_cmd.out, "materials JSON to write")->required();
  calibrate_image->add_option("--radius-mm", calibrate_image_cmd.radius_mm,
                              "use only pixels within this radius of the centre");

  MontageCommand montage_cmd;
  auto* montage = app.add_subcommand("montage", "images side by side (label TIFFs in colour, float TIFFs in grey)");
  montage->add_option("images", montage_cmd.inputs, "label TIFF, float TIFF or PNG files")->required();
  montage->add_option("--out", montage_cmd.out, "PNG to write")->required();
  montage->add_option("--titles", montage_cmd.titles, "one title per image");
  montage->add_option("--materials", montage_cmd.materials, "material count for the label palette (default 3)");

  CalibrateCommand calibrate_cmd;
  auto* calibrate = app.add_subcommand("calibrate", "fit each material's mu to scans with a known segmentation");
  calibrate->add_option("scans", calibrate_cmd.scans, "scan folders with truth")->required();
  calibrate->add_option("--out", calibrate_cmd.out, "materials JSON to write")->required();
  calibrate->add_option("--beam-hardening", calibrate_cmd.beam_hardening_degree,
                        "also fit a beam-hardening polynomial of this degree");
  calibrate->add_flag("--fit-all", calibrate_cmd.fit_all, "also fit label 0 (default: held)");
  calibrate->add_option("--projector", calibrate_cmd.projector, "auto, ray, matrix, cuda");

  BenchHtc2022Command bench_htc;
  auto* bench_htc2022 = app.add_subcommand("bench-htc2022", "the HTC2022 limited-angle benchmark (MCC)");
  bench_htc2022->add_option("data", bench_htc.data, "folder with the HTC2022 .mat files (training/, test/)")->required();
  bench_htc2022->add_option("--out", bench_htc.out, "output folder (results.csv, results.md, images/)")->required();
  bench_htc2022->add_option("--scene", bench_htc.scene, "scene config (default: built in = configs/htc2022.json)");
  bench_htc2022->add_option("--materials", bench_htc.materials, "materials JSON (default: built in)");
  bench_htc2022->add_option("--arcs", bench_htc.arcs, "arcs in degrees (default 90 80 70 60 50 40 30)");
  bench_htc2022->add_option("--starts", bench_htc.starts, "start angles in degrees (default 0 90 180 270)");
  bench_htc2022->add_option("--objects", bench_htc.objects, "object ids (default: all found)");
  bench_htc2022->add_flag("--quick", bench_htc.quick, "ta tb tc td at 90 60 30 degrees from 0, no test objects");
  bench_htc2022->add_flag("--no-test", bench_htc.no_test, "skip the test objects");
  bench_htc2022->add_option("--method", bench_htc.method, "categorical (default), sirt, dart, fbp");
  bench_htc2022->add_option("--iterations", bench_htc.iterations, "iterations (overrides the scene)");
  bench_htc2022->add_option("--beam-hardening", bench_htc.beam_hardening, "true/false (overrides the scene)");
  bench_htc2022->add_option("--support", bench_htc.support, "true/false (overrides the scene)");
  bench_htc2022->add_option("--rim-mm", bench_htc.rim_mm, "solid rim width in mm, 0: none (overrides the scene)")
      ->check(CLI::NonNegativeNumber);

  ReconstructHtc2022Command recon_htc;
  auto* reconstruct_htc2022 =
      app.add_subcommand("reconstruct-htc2022", "segment one HTC2022 sinogram with the HTC2022 scene");
  reconstruct_htc2022->add_option("file", recon_htc.input, "htc2022_*_limited.mat or *_full.mat")->required();
  reconstruct_htc2022->add_option("--out", recon_htc.out, "output folder (labels.tif, labels.png, summary.json)")
      ->required();
  reconstruct_htc2022->add_option("--scene", recon_htc.scene, "scene config (default: built in = configs/htc2022.json)");
  reconstruct_htc2022->add_option("--materials", recon_htc.materials, "materials JSON (default: built in)");
  reconstruct_htc2022->add_option("--truth", recon_htc.truth, "segmentation .mat to score (default: found by name)");
  reconstruct_htc2022->add_flag("--no-truth", recon_htc.no_truth, "do not look for a segmentation");
  reconstruct_htc2022->add_option("--method", recon_htc.method, "categorical (default), sirt, dart, fbp");
  reconstruct_htc2022->add_option("--volume", recon_htc.volume_size, "grid size (default 512, the official grid)");

  BenchCommand bench_cmd;
  auto* bench = app.add_subcommand("bench", "the paper's comparisons on simulated scenes (docs/bench.md)");
  bench->add_option("--out", bench_cmd.out, "output folder (results.csv, results.md, PNG plots)")->required();
  bench->add_flag("--quick", bench_cmd.quick, "smaller grids and fewer projection counts (minutes)");
  bench->add_option("--figure", bench_cmd.figures, "figures to make: 4, 5, 7, 11 (default all)");
  bench->add_option("--methods", bench_cmd.methods, "methods of Fig. 7 and 11 (default categorical sirt dart tvr-dart)");
  bench->add_option("--dims", bench_cmd.dims, "2 and/or 3 (default both)");
  bench->add_option("--scenarios", bench_cmd.scenarios,
                    "scenarios of Fig. 7: full360 limited120 limited90 poisson (default all)");
  bench->add_option("--config", bench_cmd.config, "JSON config for every method (default: configs/default.json)");
  auto* bench_seed = bench->add_option("--seed", bench_cmd.seed, "phantom seed (default 101)");
  bench->add_option("--seeds", bench_cmd.seeds,
                    "phantom seeds of Fig. 7 (tables and plots: their mean; other figures: the first)")
      ->excludes(bench_seed);
  bench->add_option("--size", bench_cmd.size_2d, "2D grid size (overrides the plan)");
  bench->add_option("--size-3d", bench_cmd.size_3d, "3D grid size (overrides the plan)");
  bench->add_option("--views", bench_cmd.views_2d, "2D projection counts (overrides the plan)");
  bench->add_option("--views-3d", bench_cmd.views_3d, "3D projection counts (overrides the plan)");
  bench->add_option("--fig5-iterations", bench_cmd.fig5_iterations, "iterations of Fig. 5");

  TuneCommand tune_cmd;
  auto* tune = app.add_subcommand("tune", "search a method's hyperparameters on limited-angle phantoms");
  tune->add_option("--method", tune_cmd.method, "categorical (default), dart, tvr-dart, sirt");
  tune->add_option("--out", tune_cmd.out, "config JSON to write (e.g. configs/tuned.json)")->required();
  tune->add_option("--config", tune_cmd.config, "base config (default: built in)");
  tune->add_option("--log", tune_cmd.log, "write every evaluation to this JSON file (after each one)");
  tune->add_option("--resume", tune_cmd.resume,
                   "the --log of an earlier run of the same search: its evaluations are not run again");
  tune->add_option("--scenario,--scenarios", tune_cmd.scenarios,
                   "full360, limited120 (default), limited90, poisson; several: each with every count and seed");
  tune->add_option("--dims", tune_cmd.dims, "2: parallel-beam slices (default); 3: cone-beam volumes");
  tune->add_option("--size", tune_cmd.size, "grid size (default 96 in 2D, 48 in 3D)");
  tune->add_option("--materials", tune_cmd.materials, "materials of the phantoms, 2 to 16 (default 6 in 2D, 7 in 3D)");
  tune->add_option("--feature-scale", tune_cmd.feature_scale,
                   "phantom feature scale, 1 to 4 (default 1 in 2D, the 48^3 bench's 2.67 in 3D)");
  tune->add_option("--views", tune_cmd.views, "projection counts, each on every seed (default 45)");
  tune->add_option("--seeds", tune_cmd.seeds, "phantom seeds (default 1 2)");
  tune->add_option("--candidates", tune_cmd.candidates, "random candidates of the first stage (default 12)");
  tune->add_option("--search-seed", tune_cmd.search_seed, "seed of the random search");

  std::optional<std::filesystem::path> config_file;
  auto* config_cmd = app.add_subcommand("config", "print the effective reconstruction config as JSON");
  config_cmd->add_option("--config", config_file, "a config to read (default: the built-in defaults)");

  CLI11_PARSE(app, argc, argv);
  spdlog::set_level(verbose ? spdlog::level::debug : spdlog::level::info);
  spdlog::set_pattern("%^[%l]%$ %v");
  try {
    if (*phantom) run_phantom(ph);
    if (*simulate) run_simulate(sim);
    if (*live) {
      live_cmd.progress = !live_no_progress;
      run_live(live_cmd);
    }
    if (*replay) run_replay(replay_cmd);
    if (*tune) run_tune(tune_cmd);
    if (*config_cmd) std::cout << effective_config_text(config_file);
    if (*bench) {
      for (int i = 0; i < argc; ++i) bench_cmd.command_line += (i ? " " : "") + std::string(i ? argv[i] : "dxct");
      run_bench(bench_cmd);
    }
    if (*import_htc2022) run_import_htc2022(import_htc);
    if (*reconstruct_htc2022) run_reconstruct_htc2022(recon_htc);
    if (*import_nexus) run_import_nexus(import_nx);
    if (*calibrate_image) run_calibrate_image(calibrate_image_cmd);
    if (*montage) run_montage(montage_cmd);
    if (*calibrate) run_calibrate(calibrate_cmd);
    if (*bench_htc2022) run_bench_htc2022(bench_htc);
    if (*scanner) run_scanner(scanner_cmd);
    if (*reconstruct) {
      rc.progress = !no_progress;
      if (refine_text) rc.grid_refinement = parse_grid_refinement(*refine_text, "--refine");
      run_reconstruct(rc);
    }
  } catch (const std::bad_alloc&) {
    std::cerr << "error: out of memory; the volume (or --refine, or the detector) is too large for this "
                 "machine: use a smaller grid, a larger preprocessing.bin, or a machine with more memory\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 2;
  }
  return 0;
}
