// End to end in-process: phantom -> simulate -> reconstruct, and bad input.
#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/recon_config.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <cstdio>
#include <random>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "storage/tiff_io.h"
#include "tests/recon/disc_scene.h"
#include "tests/apps/simulated_scan_test.h"
#include "tests/support/verbose.h"
#include "tests/support/expect_throw.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;

using Commands = SimulatedScanTest;

TEST_F(Commands, PhantomSimulateReconstruct2d) {
  const fs::path scan = make_scan(2, "parallel2d");
  ASSERT_TRUE(fs::exists(scan / "scan.json"));
  ASSERT_TRUE(fs::exists(scan / "truth.tif"));
  for (const std::string method : {"categorical", "sirt", "fbp"}) {
    ReconstructCommand r;
    r.scan = scan;
    r.out = dir_ / ("out_" + method);
    r.method = method;
    r.iterations = method == "categorical" ? 400 : 50;
    r.progress = false;
    run_reconstruct(r);
    ASSERT_TRUE(fs::exists(r.out / "labels.tif")) << method;
    ASSERT_TRUE(fs::exists(r.out / "labels.png")) << method;
    const auto summary = read_json(r.out / "summary.json");
    for (const char* key : {"method", "iterations", "seconds", "seconds_per_iteration", "residual",
                            "accuracy", "mean_iou", "rnmp"}) {
      EXPECT_TRUE(summary.contains(key)) << method << " " << key;
    }
    EXPECT_EQ(summary["method"], method);
    if (method == "categorical") {
      EXPECT_GT(summary["accuracy"].get<double>(), 0.95);
      // grid_refinement "auto" by default: the fine run is reported.
      ASSERT_TRUE(summary.contains("refinement_test"));
      EXPECT_EQ(summary["grid_refinement"], summary["refinement_test"]["kept"].get<bool>() ? 2 : 1);
    }
    if (method == "sirt") {
      EXPECT_GT(summary["accuracy"].get<double>(), 0.7);
    }
  }
}

// A fine grid that "auto" does not keep is timed apart: summary.json's
// seconds_per_iteration is the scan grid's alone.
TEST_F(Commands, AFineGridNotKeptIsLeftOutOfTheTimePerIteration) {
  const fs::path scan = make_scan(2, "parallel2d");
  const fs::path config = dir_ / "never_keep.json";
  std::ofstream(config) << R"({"refinement": {"keep_ratio": 1e-12, "probe_ratio": 1e9}})";
  ReconstructCommand r;
  r.scan = scan;
  r.out = dir_ / "out";
  r.config = config;
  r.iterations = 200;
  r.progress = false;
  run_reconstruct(r);
  const auto summary = read_json(r.out / "summary.json");
  const auto& test = summary["refinement_test"];
  EXPECT_FALSE(test["kept"].get<bool>()) << test.dump();
  EXPECT_EQ(summary["grid_refinement"], 1);
  EXPECT_EQ(summary["iterations"], 200);
  const double fine = test["seconds_on_fine"].get<double>();
  EXPECT_GT(fine, 0.0);
  const double start = summary["start"]["seconds"].get<double>();
  EXPECT_NEAR(summary["seconds_per_iteration"].get<double>() * 200, summary["seconds"].get<double>() - fine - start,
              1e-9);
}

// summary.json says which start the categorical run took and what it cost;
// a TVR-DART run reports its objective evaluations too, and a SIRT or
// TVR-DART start whether it was kept (keep_better_start).
TEST_F(Commands, SummaryReportsTheStartAndItsCost) {
  const fs::path scan = make_scan(2, "parallel2d");
  const auto reconstruct = [&](const std::string& method, const std::string& config_text, const std::string& name) {
    const fs::path config = dir_ / (name + ".json");
    std::ofstream(config) << config_text;
    ReconstructCommand r;
    r.scan = scan;
    r.out = dir_ / name;
    r.config = config;
    r.method = method;
    r.iterations = 60;
    r.progress = false;
    run_reconstruct(r);
    return read_json(r.out / "summary.json");
  };
  const auto tvr = reconstruct("categorical",
                               R"({"categorical": {"init": "tvr-dart", "init_tvr_dart_iterations": 25}})", "tvr");
  const auto& start = tvr["start"];
  EXPECT_EQ(start["method"], "tvr-dart") << start.dump();
  EXPECT_GT(start["iterations"].get<int>(), 0);
  EXPECT_LE(start["iterations"].get<int>(), 25);
  EXPECT_GE(start["evaluations"].get<int>(), start["iterations"].get<int>());
  EXPECT_FALSE(start["evaluation_budget_reached"].get<bool>());
  EXPECT_GT(start["seconds"].get<double>(), 0.0);
  EXPECT_LT(start["seconds"].get<double>(), tvr["seconds"].get<double>());
  const double fine_not_kept =
      tvr["refinement_test"]["kept"].get<bool>() ? 0.0 : tvr["refinement_test"]["seconds_on_fine"].get<double>();
  EXPECT_NEAR(tvr["seconds_per_iteration"].get<double>() * tvr["iterations"].get<int>(),
              tvr["seconds"].get<double>() - fine_not_kept - start["seconds"].get<double>(), 1e-9);

  const auto sirt = reconstruct(
      "categorical", R"({"categorical": {"init": "sirt", "init_sirt_iterations": 7}, "grid_refinement": 1})", "sirt");
  EXPECT_EQ(sirt["start"]["method"], "sirt") << sirt["start"].dump();
  EXPECT_EQ(sirt["start"]["iterations"], 7);
  EXPECT_FALSE(sirt["start"].contains("evaluations"));
  // The run's labels fit the objective better than the start's, so they are kept.
  EXPECT_FALSE(sirt["start"]["kept"].get<bool>());
  EXPECT_LT(sirt["label_objective"].get<double>(), sirt["start"]["label_objective"].get<double>());
  EXPECT_FALSE(start["kept"].get<bool>()) << start.dump();

  const auto uniform = reconstruct("categorical", R"({"categorical": {"init": "uniform"}})", "uniform");
  EXPECT_EQ(uniform["start"]["method"], "uniform");
  EXPECT_EQ(uniform["start"]["iterations"], 0);
  EXPECT_FALSE(uniform["start"].contains("kept"));  // nothing to keep
  // SIRT of no iterations is the uniform start, and says so.
  const auto none = reconstruct(
      "categorical", R"({"categorical": {"init": "sirt", "init_sirt_iterations": 0}, "grid_refinement": 1})", "none");
  EXPECT_EQ(none["start"]["method"], "uniform");

  const auto baseline = reconstruct("tvr-dart", "{}", "baseline");
  EXPECT_GE(baseline["evaluations"].get<int>(), baseline["iterations"].get<int>());
  EXPECT_GT(baseline["iterations"].get<int>(), 0);
  EXPECT_FALSE(baseline["evaluation_budget_reached"].get<bool>());
}

TEST_F(Commands, NoisyIntensityFanBeam) {
  const fs::path scan = make_scan(2, "fan2d", 5e4);
  ASSERT_TRUE(fs::exists(scan / "flat.tif"));
  ReconstructCommand r;
  r.scan = scan;
  r.out = dir_ / "out";
  r.iterations = 400;
  r.progress = false;
  run_reconstruct(r);
  const nlohmann::json uniform = read_json(r.out / "summary.json");
  EXPECT_GT(uniform["accuracy"].get<double>(), 0.93);
  EXPECT_EQ(uniform["ray_weights"], "uniform");

  // Weighted by transmission (photon statistics): the rays through the
  // object count less, so the weighted residual is smaller.
  const fs::path config = dir_ / "weights.json";
  std::ofstream(config) << R"({"preprocessing": {"weights": "transmission"}})";
  r.config = config;
  r.out = dir_ / "weighted";
  run_reconstruct(r);
  const nlohmann::json weighted = read_json(r.out / "summary.json");
  EXPECT_GT(weighted["accuracy"].get<double>(), 0.93);
  EXPECT_EQ(weighted["ray_weights"], "transmission");
  EXPECT_LT(weighted["residual"].get<double>(), 0.8 * uniform["residual"].get<double>());
}

TEST_F(Commands, ConeBeam3dWritesThreeSlices) {
  const fs::path scan = make_scan(3, "cone3d");
  ReconstructCommand r;
  r.scan = scan;
  r.out = dir_ / "out";
  r.iterations = 100;
  r.progress = false;
  run_reconstruct(r);
  for (const char* f : {"labels.tif", "labels_axial.png", "labels_coronal.png", "labels_sagittal.png"})
    EXPECT_TRUE(fs::exists(r.out / f)) << f;
}

TEST_F(Commands, RefinedGridSegmentsAnObjectFinerThanTheGrid) {
  // A phantom 2x finer than the 64^2 grid, fan beam, 30 views. On the
  // scan's grid the voxels that two materials share fit no one material and
  // pull boundaries astray (95.3%); on the 2x grid the boundaries run where
  // they are (99.6%), and the labels come back on the scan's grid. (With a
  // phantom 4x finer the 2x grid gains less: docs/method.md, "Accuracy in detail".)
  PhantomCommand p;
  p.out = dir_ / "phantom";
  p.size = 64;
  p.supersample = 2;
  p.feature_scale = 2;  // the features of a 128^2 phantom, in voxels
  p.seed = 5;
  p.geometry = "fan2d";
  p.views = 30;
  run_phantom(p);
  const fs::path scan = simulate(p.out, "scan");
  double accuracy[3] = {0, 0, 0};
  nlohmann::json refined_summary;
  for (int f : {1, 2}) {
    ReconstructCommand r;
    r.scan = scan;
    r.out = dir_ / ("refine" + std::to_string(f));
    r.grid_refinement = f;
    r.progress = false;
    run_reconstruct(r);
    const auto summary = read_json(r.out / "summary.json");
    EXPECT_EQ(summary["grid_refinement"], f);
    accuracy[f] = summary["accuracy"].get<double>();
    if (f == 2) refined_summary = summary;
    const auto labels = storage::read_label_tiff(r.out / "labels.tif");
    EXPECT_EQ(labels.ny, 64);
    EXPECT_EQ(labels.nx, 64);
  }
  if (test_support::verbose()) std::printf("refine 1: %.4f  refine 2: %.4f\n", accuracy[1], accuracy[2]);
  EXPECT_GT(accuracy[2], accuracy[1] + 0.03);
  EXPECT_GT(accuracy[2], 0.99);

  // --refine auto, the default, keeps the 2x grid here: its labels fit the
  // data far better.
  ReconstructCommand a;
  a.scan = scan;
  a.out = dir_ / "refine-auto";
  a.progress = false;
  run_reconstruct(a);
  const auto summary = read_json(a.out / "summary.json");
  EXPECT_EQ(summary["grid_refinement"], 2);
  EXPECT_EQ(summary["config"]["grid_refinement"], "auto");
  EXPECT_EQ(summary["refinement_test"]["kept"], true) << summary["refinement_test"].dump();
  EXPECT_LE(summary["refinement_test"]["final_ratio"].get<double>(), 0.3);
  EXPECT_EQ(summary["accuracy"], refined_summary["accuracy"]);
  // SIRT stays on the scan's grid under auto.
  a.out = dir_ / "sirt-auto";
  a.method = "sirt";
  run_reconstruct(a);
  EXPECT_EQ(read_json(a.out / "summary.json")["grid_refinement"], 1);

  ReconstructCommand bad;
  bad.scan = scan;
  bad.out = dir_ / "refused";
  bad.grid_refinement = -1;
  EXPECT_THROW(run_reconstruct(bad), std::invalid_argument);
  EXPECT_FALSE(fs::exists(bad.out));
}

TEST_F(Commands, CroppedAndBinnedDetector) {
  // A fan-beam detector three times finer than the voxels (216 pixels of
  // 0.5 mm): binned by 3 and cropped to the object's shadow it is as good as
  // a native 1.5 mm detector. A binned pixel averages the line integrals
  // over its width, which its sub-rays model (the default) and its centre
  // ray matches only away from edges.
  PhantomCommand p;
  p.out = dir_ / "phantom";
  p.size = 48;
  p.materials = 3;
  p.geometry = "fan2d";
  p.views = 24;
  p.detector_cols = 216;
  p.feature_scale = 4;
  run_phantom(p);
  auto tmpl = read_json(p.out / "scan.json");
  for (auto& v : tmpl["geometry"]["vectors"]) {
    v[4] = v[4].get<double>() / 3;
    v[5] = v[5].get<double>() / 3;
  }
  std::ofstream(p.out / "scan.json") << tmpl.dump();
  const fs::path scan = simulate(p.out, "scan");

  const fs::path config = dir_ / "window.json";
  std::ofstream(config) << R"({"preprocessing": {"crop": [0, 30, 0, 156], "bin": 3}})";
  ReconstructCommand r;
  r.scan = scan;
  r.out = dir_ / "out";
  r.config = config;
  r.iterations = 400;
  r.progress = false;
  run_reconstruct(r);
  EXPECT_GT(read_json(r.out / "summary.json")["accuracy"].get<double>(), 0.98);
  EXPECT_EQ(read_json(r.out / "summary.json")["detector_bin"], 3);

  // auto: pixels a third of a voxel wide at the axis are binned by 3.
  std::ofstream(config) << R"({"preprocessing": {"bin": "auto", "subrays": 1}})";  // the centre ray
  r.out = dir_ / "auto";
  run_reconstruct(r);
  EXPECT_EQ(read_json(r.out / "summary.json")["detector_bin"], 3);
  EXPECT_EQ(read_json(r.out / "summary.json")["subrays"], 1);
  const double centre_ray = read_json(r.out / "summary.json")["residual"].get<double>();
  EXPECT_GT(read_json(r.out / "summary.json")["accuracy"].get<double>(), 0.98);
  // The defaults ("bin": "auto", "subrays": "bin"): binned by 3, each binned
  // pixel as its own 3 rays; the model matches the binned data (noise-free,
  // made by the same rays), so the labels fit them far better.
  r.config.reset();
  r.out = dir_ / "subrays";
  run_reconstruct(r);
  EXPECT_EQ(read_json(r.out / "summary.json")["detector_bin"], 3);
  EXPECT_EQ(read_json(r.out / "summary.json")["subrays"], 3);
  EXPECT_GT(read_json(r.out / "summary.json")["accuracy"].get<double>(), 0.98);
  EXPECT_LT(read_json(r.out / "summary.json")["residual"].get<double>(), 0.5 * centre_ray);
  // "bin": 1 keeps every pixel.
  std::ofstream(config) << R"({"preprocessing": {"bin": 1}})";
  r.config = config;
  r.out = dir_ / "unbinned";
  run_reconstruct(r);
  EXPECT_EQ(read_json(r.out / "summary.json")["detector_bin"], 1);
  EXPECT_EQ(read_json(r.out / "summary.json")["subrays"], 1);

  std::ofstream(config) << R"({"preprocessing": {"crop": [0, 100, 0, 130]}})";
  r.out = dir_ / "refused";
  try {
    run_reconstruct(r);
    ADD_FAILURE() << "a crop wider than the detector was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("preprocessing.crop"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(r.out));
}

TEST_F(Commands, BadInputWritesNothing) {
  ReconstructCommand r;
  r.scan = dir_ / "missing";
  r.out = dir_ / "out";
  r.progress = false;
  EXPECT_ANY_THROW(run_reconstruct(r));
  EXPECT_FALSE(fs::exists(r.out / "labels.tif"));

  const fs::path scan = make_scan(2, "parallel2d");
  r.scan = scan;
  r.method = "medain";
  EXPECT_THROW(run_reconstruct(r), std::invalid_argument);
  EXPECT_FALSE(fs::exists(r.out / "labels.tif"));

  // A truncated projections file.
  fs::resize_file(scan / "projections.tif", fs::file_size(scan / "projections.tif") / 2);
  r.method = "categorical";
  EXPECT_ANY_THROW(run_reconstruct(r));
  EXPECT_FALSE(fs::exists(r.out / "labels.tif"));

  SimulateCommand s;
  s.like = dir_ / "phantom";
  s.phantom = dir_ / "phantom" / "labels.tif";
  s.out = dir_ / "scan2";
  s.photons = 1e6;
  EXPECT_THROW(run_simulate(s), std::invalid_argument);
  // A 3D phantom for a 2D template: refused naming both shapes.
  s.photons.reset();
  const storage::LabelVolume slice = storage::read_label_tiff(dir_ / "phantom" / "labels.tif");
  std::vector<uint8_t> stack(slice.labels);
  stack.insert(stack.end(), slice.labels.begin(), slice.labels.end());
  storage::write_label_tiff(dir_ / "stack.tif", stack, 2, slice.ny, slice.nx);
  s.phantom = dir_ / "stack.tif";
  test_support::expect_throw_with<std::invalid_argument>([&] { run_simulate(s); }, "phantom is 2 x");
  EXPECT_FALSE(fs::exists(s.out));
}

// dxct phantom refuses what would make a template dxct cannot read.
// A phantom's folder holds a template scan.json without data; a scan's
// scan.json (with data) is not replaced by one.
TEST_F(Commands, PhantomDoesNotOverwriteAScan) {
  const fs::path scan = make_scan(2, "parallel2d");
  auto text = [](const fs::path& f) {
    std::ifstream in(f);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  const std::string before = text(scan / "scan.json");
  PhantomCommand p;
  p.out = scan;
  p.size = 16;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_phantom(p); }, "holds a scan");
  EXPECT_EQ(text(scan / "scan.json"), before);
  p.out = dir_ / "phantom";  // a phantom's own folder: written again
  EXPECT_NO_THROW(run_phantom(p));
}

TEST_F(Commands, PhantomRefusesValuesThatMakeNoScan) {
  PhantomCommand p;
  p.out = dir_ / "phantom";
  p.size = 16;
  for (double voxel : {0.0, -1.0, double(NAN)}) {
    p.voxel_mm = voxel;
    EXPECT_THROW(run_phantom(p), std::invalid_argument) << voxel;
  }
  p.voxel_mm = 1.0;
  p.mu_max_per_mm = INFINITY;
  EXPECT_THROW(run_phantom(p), std::invalid_argument);
  p.mu_max_per_mm = 0.04;
  p.detector_cols = -5;
  EXPECT_THROW(run_phantom(p), std::invalid_argument);
  p.detector_cols = 0;
  p.detector_rows = 5;  // 2D: one row
  EXPECT_THROW(run_phantom(p), std::invalid_argument);
  p.detector_rows = 0;
  for (double scale : {0.5, 4.5, double(NAN)}) {
    p.feature_scale = scale;
    test_support::expect_throw_with<std::invalid_argument>([&] { run_phantom(p); },
                                                           "--feature-scale must be between 1");
  }
  p.feature_scale = 1.0;
  // The generator's limits, under the flags' names (it makes 2 to 16
  // materials on grids of 16 and more).
  p.materials = 17;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_phantom(p); },
      "--materials must be between 2 and 16 (air and the phantom's materials), got 17");
  p.materials = 5;
  p.size = 12;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_phantom(p); }, "--size must be at least 16");
  EXPECT_FALSE(fs::exists(p.out));
}

// dxct live checks --timeout, and a server that cannot listen leaves no
// empty --out behind.
TEST_F(Commands, LiveRefusesABadTimeoutAndLeavesNoFolderWhenItCannotListen) {
  LiveCommand l;
  l.out = dir_ / "live";
  l.listen = "127.0.0.1:0";
  for (double t : {-1.0, 0.0, double(NAN)}) {
    l.timeout_s = t;
    EXPECT_THROW(run_live(l), std::invalid_argument) << t;
  }
  l.timeout_s.reset();
  l.listen = "256.1.1.1:0";
  EXPECT_ANY_THROW(run_live(l));
  EXPECT_FALSE(fs::exists(l.out));
}

// --out is checked before the scan is read (a long run is not lost at its
// end), and a result that cannot replace the previous one (a folder stands
// where its preview goes) leaves the previous one as it was.
TEST_F(Commands, TheOutputFolderIsCheckedFirstAndAFailedWriteKeepsTheOldResult) {
  ReconstructCommand r;
  r.scan = dir_ / "missing";
  r.out = dir_ / "a_file";
  r.progress = false;
  std::ofstream(r.out) << "x";
  try {
    run_reconstruct(r);
    FAIL() << "--out naming a file was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("--out"), std::string::npos) << e.what();
  }
  const fs::path scan = make_scan(2, "parallel2d");
  r.scan = scan;
  r.out = scan;
  EXPECT_THROW(run_reconstruct(r), std::invalid_argument);
  EXPECT_TRUE(fs::exists(scan / "truth.tif"));

  r.out = dir_ / "out";
  r.method = "sirt";
  r.iterations = 20;
  run_reconstruct(r);
  const auto old_summary = read_json(r.out / "summary.json");
  fs::remove(r.out / "labels.png");
  fs::create_directories(r.out / "labels.png");  // the next run cannot write its preview
  r.method = "fbp";
  EXPECT_THROW(run_reconstruct(r), std::runtime_error);
  EXPECT_EQ(read_json(r.out / "summary.json"), old_summary);
  EXPECT_TRUE(fs::exists(r.out / "labels.tif"));
  for (const auto& entry : fs::directory_iterator(r.out)) {
    EXPECT_NE(entry.path().filename().string().rfind(".staging-", 0), 0u) << entry.path();
  }
}

// Materials nearly free to merge under the TV prior are named, with the
// setting that keeps them apart; "gap" or farther materials get no warning.
TEST(CloseMaterials, AreWarnedAboutUnderRangeNormalization) {
  const auto w = close_materials_warning({0.0202, 0.0, 0.0200}, recon::DataNormalization::range);
  ASSERT_TRUE(w.has_value());
  EXPECT_NE(w->find("materials 2 and 0"), std::string::npos) << *w;
  EXPECT_NE(w->find("set it to \"gap\""), std::string::npos) << *w;
  EXPECT_FALSE(close_materials_warning({0.0, 0.0200, 0.0202}, recon::DataNormalization::gap));
  EXPECT_FALSE(close_materials_warning({0.0, 0.008, 0.016, 0.024, 0.032, 0.04}, recon::DataNormalization::range));
  EXPECT_FALSE(close_materials_warning({0.0}, recon::DataNormalization::range));
}

// summary.json's "converged" is false where the data fit several
// segmentations equally (one view: any arrangement along a ray with the
// same sum), and true on a well-posed scene.
TEST(RunMethod, ReportsWhetherTheDistributionConverged) {
  ReconConfig config;
  config.categorical.iterations = 400;
  config.categorical.tv_weight = 0.0;
  const auto one_view = recon::test_scenes::make_disc_scene({0.0}, 16);
  EXPECT_FALSE(run_method("categorical", one_view.problem, config).details["converged"].get<bool>());
  config.categorical.tv_weight = ReconConfig{}.categorical.tv_weight;
  const auto many = recon::test_scenes::make_disc_scene(recon::test_scenes::golden_angles(24), 16);
  EXPECT_TRUE(run_method("categorical", many.problem, config).details["converged"].get<bool>());
}

}  // namespace
}  // namespace dxct::apps
