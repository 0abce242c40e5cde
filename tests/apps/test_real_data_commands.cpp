// import htc2022, calibrate and bench-htc2022 end to end, in-process, on a
// small synthetic challenge folder written with libmatio in the challenge's
// layout (no file from outside the repository): a disc with two holes whose
// sinogram our projector renders in the importer's geometry, stored
// column-major as MATLAB does; plus negative optical depths and unevenly
// spaced angles.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "apps/dxct/commands.h"
#include "apps/dxct/htc2022_scene.h"
#include "apps/dxct/real_data_commands.h"
#include "recon/metrics/mcc.h"
#include "recon/projector/projector.h"
#include "storage/scan_folder.h"
#include "storage/tiff_io.h"
#include "tests/support/htc2022_mat_writer.h"
#include "tests/support/expect_throw.h"
#include "tests/support/temp_dir_test.h"
#include "tests/support/verbose.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;
using test_support::HtcMat;

constexpr int64_t kN = 40;     // grid
constexpr int64_t kDet = 48;   // detector bins (covers the grid)
constexpr double kMu = 0.0327;

std::vector<uint8_t> phantom() {
  std::vector<uint8_t> l(kN * kN, 0);
  for (int64_t i = 0; i < kN; ++i)
    for (int64_t j = 0; j < kN; ++j) {
      const double x = j - (kN - 1) / 2.0, y = (kN - 1) / 2.0 - i;
      if (x * x + y * y < 17.0 * 17.0) l[i * kN + j] = 1;
      if (std::hypot(x - 6, y - 5) < 4.5) l[i * kN + j] = 0;   // upper right hole
      if (std::abs(x + 7) < 3 && std::abs(y + 4) < 6) l[i * kN + j] = 0;  // lower left slot
    }
  return l;
}

// Renders the phantom in the geometry the importer derives from `m`.
std::vector<double> render(const HtcMat& m, const std::vector<double>& angles, const std::vector<uint8_t>& labels,
                           double air_offset) {
  storage::Htc2022Sinogram d;
  d.angles = static_cast<int64_t>(angles.size());
  d.detectors = kDet;
  d.angles_deg = angles;
  d.source_origin_mm = m.parameters.at("distanceSourceOrigin").row_major[0];
  d.source_detector_mm = m.parameters.at("distanceSourceDetector").row_major[0];
  d.magnification = m.parameters.at("geometricMagnification").row_major[0];
  d.effective_pixel_mm = m.parameters.at("effectivePixelSizePost").row_major[0];
  const auto h = storage::htc2022_scan_header(d, storage::htc2022_builtin_materials().materials, kN);
  const auto p = recon::make_projector(h.geometry, h.volume);
  std::vector<float> x(labels.size());
  for (size_t i = 0; i < x.size(); ++i) x[i] = labels[i] ? static_cast<float>(kMu) : 0.0f;
  const at::Tensor tau = p->forward(at::tensor(x)).reshape({-1}).contiguous();
  std::vector<double> out(tau.numel());
  for (int64_t i = 0; i < tau.numel(); ++i) {
    const double t = tau[i].item<float>();
    out[i] = t > 0 ? t : air_offset;  // the real data dips below 0 next to the object
  }
  return out;
}

class RealDataCommands : public test_support::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    fs::create_directories(dir_ / "training");
    fs::create_directories(dir_ / "test");
    labels_ = phantom();
    for (double a = 0; a <= 360 + 1e-9; a += 2) full_angles_.push_back(a);
    HtcMat full = HtcMat::valid(static_cast<int64_t>(full_angles_.size()), kDet, full_angles_);
    full.top["sinogram"] = test_support::MatValue::matrix(full_angles_.size(), kDet,
                                                          render(full, full_angles_, labels_, -0.004));
    full.write(dir_ / "training" / "htc2022_syn_full.mat");
    test_support::write_mat_labels(dir_ / "training" / "htc2022_syn_full_recon_fbp_seg.mat", "reconFullFbpSeg",
                                   kN, kN, labels_);
    std::vector<double> limited;
    for (double a = 10; a <= 70 + 1e-9; a += 2) limited.push_back(a);
    HtcMat lim = HtcMat::valid(static_cast<int64_t>(limited.size()), kDet, limited);
    lim.struct_name = "CtDataLimited";
    lim.top["sinogram"] = test_support::MatValue::matrix(limited.size(), kDet, render(lim, limited, labels_, -0.004));
    lim.write(dir_ / "test" / "htc2022_01x_limited.mat");
    test_support::write_mat_labels(dir_ / "test" / "htc2022_01x_recon_fbp_seg.mat", "reconFullFbpSeg", kN, kN,
                                   labels_);
  }

  static nlohmann::json read_json(const fs::path& path) {
    std::ifstream in(path);
    return nlohmann::json::parse(in);
  }

  std::vector<uint8_t> labels_;
  std::vector<double> full_angles_;
};

TEST_F(RealDataCommands, ImportThenFbpMatchesTheSegmentation) {
  ImportHtc2022Command imp;
  imp.input = dir_ / "training" / "htc2022_syn_full.mat";
  imp.out = dir_ / "scan";
  imp.volume_size = kN;
  run_import_htc2022(imp);
  const storage::Scan scan = storage::read_scan_folder(imp.out);
  EXPECT_EQ(scan.truth, labels_);  // found by name, rows and columns as MATLAB's
  EXPECT_EQ(scan.header.geometry.projection_count(), static_cast<int64_t>(full_angles_.size()));
  ReconstructCommand r;
  r.scan = imp.out;
  r.out = dir_ / "fbp";
  r.method = "fbp";
  r.progress = false;
  run_reconstruct(r);
  EXPECT_GT(read_json(r.out / "summary.json")["accuracy"].get<double>(), 0.95);
  // Negative optical depths through the categorical solver: finite, accurate.
  r.out = dir_ / "cat";
  r.method = "categorical";
  r.iterations = 150;
  run_reconstruct(r);
  EXPECT_GT(read_json(r.out / "summary.json")["accuracy"].get<double>(), 0.97);

  imp.out = dir_ / "bad";
  imp.input = dir_ / "missing.mat";
  EXPECT_ANY_THROW(run_import_htc2022(imp));
  EXPECT_FALSE(fs::exists(imp.out / "scan.json"));
}

TEST_F(RealDataCommands, CalibrateRecoversMuAndALinearBeam) {
  ImportHtc2022Command imp;
  imp.input = dir_ / "training" / "htc2022_syn_full.mat";
  imp.out = dir_ / "scan";
  imp.volume_size = kN;
  run_import_htc2022(imp);
  CalibrateCommand cal;
  cal.scans = {imp.out};
  cal.out = dir_ / "materials.json";
  cal.beam_hardening_degree = 2;
  run_calibrate(cal);
  const auto file = storage::read_material_file(cal.out);
  EXPECT_DOUBLE_EQ(file.materials[0].mu_per_mm, 0.0);
  EXPECT_NEAR(file.materials[1].mu_per_mm, kMu, 0.002 * kMu);
  ASSERT_EQ(file.beam_hardening.size(), 2u);
  // The synthetic beam is linear: the polynomial is close to the identity
  // over the data's range (tau up to about 0.16).
  for (const double t : {0.05, 0.1, 0.15}) {
    EXPECT_NEAR(file.beam_hardening[0] * t + file.beam_hardening[1] * t * t, t, 0.02 * t);
  }
  // The depths it was fitted on are recorded.
  const double tau_max = read_json(cal.out)["beam_hardening"]["tau_max"].get<double>();
  EXPECT_GT(tau_max, 0.1);
  EXPECT_LT(tau_max, 0.3);
  EXPECT_DOUBLE_EQ(file.beam_hardening_tau_max, tau_max);  // read back for the linearization
  // Importing with the calibrated file and its linearization.
  imp.out = dir_ / "scan_bh";
  imp.materials = cal.out;
  imp.beam_hardening = true;
  run_import_htc2022(imp);
  EXPECT_NEAR(storage::read_scan_folder(imp.out).header.materials[1].mu_per_mm, kMu, 0.002 * kMu);
  // Its depths are linearized already: no beam-hardening fit on them.
  cal.scans = {imp.out};
  try {
    run_calibrate(cal);
    ADD_FAILURE() << "a beam-hardening fit on linearized depths";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("linearized when imported"), std::string::npos) << e.what();
  }
  // Scans whose labels name other materials are not calibrated together.
  imp.out = dir_ / "renamed";
  imp.materials = dir_ / "renamed.json";
  imp.beam_hardening = false;
  std::ofstream(*imp.materials) << R"({"materials": [{"name": "air", "mu_per_mm": 0},
                                                     {"name": "pvc", "mu_per_mm": 0.05}]})";
  run_import_htc2022(imp);
  cal.scans = {dir_ / "scan", imp.out};
  cal.beam_hardening_degree.reset();
  try {
    run_calibrate(cal);
    ADD_FAILURE() << "scans with other material names calibrated together";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("same materials in the same order"), std::string::npos) << e.what();
  }
  imp.materials.reset();
  // A scan without truth cannot calibrate.
  imp.out = dir_ / "no_truth";
  imp.no_truth = true;
  run_import_htc2022(imp);
  cal.scans = {imp.out};
  EXPECT_THROW(run_calibrate(cal), std::invalid_argument);
}

// A fit whose polynomial turns within the measured depths is refused: the
// rays through the disc's thick middle are measured at 0.3 of their depth
// (as where a detector saturates dark), so over the low depths the fit
// climbs to the thick rays' model and must fall back to the thin rays'.
TEST_F(RealDataCommands, CalibrateRefusesABeamHardeningFitThatTurns) {
  HtcMat m = HtcMat::valid(static_cast<int64_t>(full_angles_.size()), kDet, full_angles_);
  std::vector<double> tau = render(m, full_angles_, labels_, 0.0);
  const double peak = *std::max_element(tau.begin(), tau.end());
  for (double& t : tau) {
    if (t > 0.7 * peak) t *= 0.3;
  }
  m.top["sinogram"] = test_support::MatValue::matrix(full_angles_.size(), kDet, tau);
  m.write(dir_ / "drooped.mat");
  ImportHtc2022Command imp;
  imp.input = dir_ / "drooped.mat";
  imp.out = dir_ / "drooped";
  imp.volume_size = kN;
  imp.truth = dir_ / "training" / "htc2022_syn_full_recon_fbp_seg.mat";
  run_import_htc2022(imp);
  CalibrateCommand cal;
  cal.scans = {imp.out};
  cal.out = dir_ / "materials.json";
  cal.beam_hardening_degree = 3;
  try {
    run_calibrate(cal);
    ADD_FAILURE() << "a turning beam-hardening polynomial was written";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("does not increase"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(cal.out));
  // The same scan without the fit calibrates.
  cal.beam_hardening_degree.reset();
  run_calibrate(cal);
  EXPECT_TRUE(fs::exists(cal.out));
}

TEST_F(RealDataCommands, BenchScoresTrainingArcsAndTestObjects) {
  BenchHtc2022Command b;
  b.data = dir_;
  b.out = dir_ / "bench";
  b.arcs = {90};
  b.starts = {0, 180};
  b.iterations = 150;
  b.beam_hardening = false;  // the synthetic beam is monochromatic
  b.rim_mm = 0.0;            // the small phantom's slot comes within 3 pixels of its edge
  run_bench_htc2022(b);
  std::ifstream csv(b.out / "results.csv");
  std::string header, line;
  std::getline(csv, header);
  EXPECT_EQ(header.rfind("object,set,arc_deg,start_deg,views,method,mcc", 0), 0u);
  int rows = 0;
  while (std::getline(csv, line)) {
    ++rows;
    std::stringstream s(line);
    std::vector<std::string> cells;
    for (std::string c; std::getline(s, c, ',');) cells.push_back(c);
    ASSERT_GE(cells.size(), 7u);
    EXPECT_GT(std::stod(cells[6]), 0.8) << line;
    if (cells[0] == "01x") {
      EXPECT_EQ(cells[1], "test");
      EXPECT_EQ(cells[2], "60.0");  // the official limited arc, 10..70
      EXPECT_EQ(cells[4], "31");
    } else {
      EXPECT_EQ(cells[4], "46");  // 0.. 90 in 2 degree steps
    }
  }
  EXPECT_EQ(rows, 3);
  EXPECT_TRUE(fs::exists(b.out / "results.md"));
  EXPECT_TRUE(fs::exists(b.out / "images" / "syn_090_000.png"));
  EXPECT_TRUE(fs::exists(b.out / "images" / "syn_090_180.png"));
  EXPECT_TRUE(fs::exists(b.out / "images" / "01x_060_010.png"));

  b.objects = {"nope"};
  EXPECT_THROW(run_bench_htc2022(b), std::invalid_argument);
  b.objects = {"01x"};  // a test object, which --no-test leaves out: the message says so
  b.no_test = true;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench_htc2022(b); },
      "every object chosen is a test object");
}

// A bench stopped by an error keeps its own rows beside its own scene.json,
// and no earlier run's results.md: here the second object's file is not a
// MATLAB file, after the first object's run.
TEST_F(RealDataCommands, AnInterruptedBenchLeavesOnlyItsOwnFiles) {
  fs::copy_file(dir_ / "test" / "htc2022_01x_recon_fbp_seg.mat", dir_ / "test" / "htc2022_02x_recon_fbp_seg.mat");
  std::ofstream(dir_ / "test" / "htc2022_02x_limited.mat") << "not a MATLAB file";
  BenchHtc2022Command b;
  b.data = dir_;
  b.out = dir_ / "bench";
  b.objects = {"01x", "02x"};
  b.iterations = 150;
  b.beam_hardening = false;
  b.rim_mm = 0.0;
  fs::create_directories(b.out);
  std::ofstream(b.out / "results.md") << "an earlier run's table";
  std::ofstream(b.out / "scene.json") << "an earlier run's scene";
  EXPECT_ANY_THROW(run_bench_htc2022(b));
  EXPECT_FALSE(fs::exists(b.out / "results.md"));
  EXPECT_EQ(read_json(b.out / "scene.json")["beam_hardening"], false);
  std::ifstream csv(b.out / "results.csv");
  std::string line;
  int rows = 0;
  while (std::getline(csv, line)) rows += line.rfind("01x,", 0) == 0;
  EXPECT_EQ(rows, 1);
}

TEST_F(RealDataCommands, UnevenAnglesAndNegativeDepths) {
  const std::vector<double> angles{0, 3, 4, 11, 30, 31, 32, 47, 60, 75, 88, 90, 91.5, 140, 200, 201, 290};
  HtcMat m = HtcMat::valid(static_cast<int64_t>(angles.size()), kDet, angles);
  auto sino = render(m, angles, labels_, -0.01);
  m.top["sinogram"] = test_support::MatValue::matrix(angles.size(), kDet, sino);
  m.write(dir_ / "uneven.mat");
  const auto data = storage::read_htc2022_sinogram(dir_ / "uneven.mat");
  std::vector<int64_t> all(angles.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int64_t>(i);
  Htc2022Scene scene;
  scene.recon.categorical.iterations = 100;
  scene.beam_hardening = false;
  scene.support_rim_mm = 0.0;  // the small phantom's slot comes within 3 pixels of its edge
  for (const std::string method : {"categorical", "sirt", "fbp"}) {
    const auto run = reconstruct_htc2022(data, all, storage::htc2022_builtin_materials(), scene, method, kN);
    ASSERT_EQ(run.labels.size(), labels_.size());
    EXPECT_TRUE(std::isfinite(recon::matthews_correlation(run.labels, labels_))) << method;
    if (method == "categorical") {
      EXPECT_GT(recon::matthews_correlation(run.labels, labels_), 0.8);
      ASSERT_TRUE(run.disc.has_value());
      EXPECT_NEAR(run.disc->radius_mm, 17.0 * data.effective_pixel_mm, 2 * data.effective_pixel_mm);
    }
  }
  // The TVR-DART start works on the same uneven, partly negative data.
  scene.init = "tvr-dart";
  scene.recon.categorical.init_tvr_dart_iterations = 200;
  const auto tvr = reconstruct_htc2022(data, all, storage::htc2022_builtin_materials(), scene, "categorical", kN);
  EXPECT_GT(recon::matthews_correlation(tvr.labels, labels_), 0.8);
  // The run reports its start (reconstruct-htc2022's summary.json "start").
  ASSERT_TRUE(tvr.start.has_value());
  EXPECT_EQ(tvr.start->kind, recon::InitKind::tvr_dart);
  EXPECT_GT(tvr.start->iterations, 0);
  EXPECT_GE(tvr.start->evaluations, tvr.start->iterations);
  EXPECT_LT(tvr.start->seconds, tvr.seconds);
  EXPECT_EQ(arc_indices(angles, 30, 2), (std::vector<int64_t>{4, 5, 6}));
  // An arc past 360 degrees goes on from 0 (not from the 0-degree view where
  // a 360-degree one is measured); one up to 360 does not.
  EXPECT_EQ(arc_indices(angles, 280, 100), (std::vector<int64_t>{0, 1, 2, 3, 16}));
  std::vector<double> full;
  for (int k = 0; k <= 12; ++k) full.push_back(30.0 * k);  // 0, 30, ..., 360
  EXPECT_EQ(arc_indices(full, 270, 90), (std::vector<int64_t>{9, 10, 11, 12}));
  EXPECT_EQ(arc_indices(full, 300, 90), (std::vector<int64_t>{1, 10, 11, 12}));
}

// A solid rim (support.rim_mm): the categorical run keeps a band inside the
// fitted outline acrylic, and on 30 degrees of data from an air start it
// helps.
TEST_F(RealDataCommands, SolidRimIsKeptAcrylic) {
  HtcMat m = HtcMat::valid(static_cast<int64_t>(full_angles_.size()), kDet, full_angles_);
  m.top["sinogram"] = test_support::MatValue::matrix(full_angles_.size(), kDet,
                                                     render(m, full_angles_, labels_, -0.004));
  m.write(dir_ / "rim.mat");
  const auto data = storage::read_htc2022_sinogram(dir_ / "rim.mat");
  const std::vector<int64_t> arc = arc_indices(data.angles_deg, 0, 30);
  Htc2022Scene scene;
  scene.recon.categorical.iterations = 150;
  // The TV epsilon the gain below was measured with (the shipped 0.02 smooths
  // this small synthetic disc enough that it gains nothing from the rim; on
  // the real tb at 30 degrees the rim is worth +0.106 MCC with 0.02).
  scene.recon.categorical.tv_epsilon = 0.01;
  scene.beam_hardening = false;
  scene.init_fill = 0.0;  // start from air: the rim must come from the prior
  scene.support_rim_mm = 0.0;
  const auto plain = reconstruct_htc2022(data, arc, storage::htc2022_builtin_materials(), scene, "categorical", kN);
  const double px = data.effective_pixel_mm;
  scene.support_rim_mm = 2.5 * px;
  const auto rim = reconstruct_htc2022(data, arc, storage::htc2022_builtin_materials(), scene, "categorical", kN);
  ASSERT_TRUE(rim.disc.has_value());
  int64_t band = 0;
  for (int64_t i = 0; i < kN; ++i) {
    for (int64_t j = 0; j < kN; ++j) {
      const double x = (j - (kN - 1) / 2.0) * px - rim.disc->cx_mm, y = ((kN - 1) / 2.0 - i) * px - rim.disc->cy_mm;
      const double depth = rim.disc->radius_mm - std::hypot(x, y);
      if (depth > 0.05 * px && depth < scene.support_rim_mm - 0.05 * px) {
        ++band;
        EXPECT_EQ(rim.labels[i * kN + j], 1) << "voxel " << i << ", " << j << " on the rim";
      }
    }
  }
  EXPECT_GT(band, 100);
  const double mcc_plain = recon::matthews_correlation(plain.labels, labels_);
  const double mcc_rim = recon::matthews_correlation(rim.labels, labels_);
  if (test_support::verbose()) std::printf("30 degrees: MCC %.4f without the rim, %.4f with it\n", mcc_plain, mcc_rim);
  EXPECT_GT(mcc_rim, mcc_plain + 0.02);  // measured: 0.840 -> 0.888
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"support", {{"rim_mm", -1}}}}), std::invalid_argument);
  EXPECT_DOUBLE_EQ(parse_htc2022_scene(nlohmann::json{{"support", {{"rim_mm", 1.5}}}}).support_rim_mm, 1.5);
}

// One challenge file segmented as an entry would: outputs, the MCC against
// the segmentation found by name, and clear refusals.
TEST_F(RealDataCommands, ReconstructHtc2022SegmentsOneFile) {
  const fs::path scene = dir_ / "scene.json";
  std::ofstream(scene) << R"({"recon": {"categorical": {"iterations": 150}}, "beam_hardening": false,
                              "support": {"rim_mm": 0.0}})";
  ReconstructHtc2022Command c;
  c.input = dir_ / "test" / "htc2022_01x_limited.mat";
  c.out = dir_ / "seg01x";
  c.scene = scene;
  c.volume_size = kN;
  run_reconstruct_htc2022(c);
  const auto labels = storage::read_label_tiff(c.out / "labels.tif");
  ASSERT_EQ(labels.labels.size(), labels_.size());
  EXPECT_GT(recon::matthews_correlation(labels.labels, labels_), 0.8);
  const nlohmann::json summary = read_json(c.out / "summary.json");
  EXPECT_EQ(summary["views"], 31);
  EXPECT_NEAR(summary["mcc"].get<double>(), recon::matthews_correlation(labels.labels, labels_), 1e-9);
  EXPECT_DOUBLE_EQ(summary["first_angle_deg"].get<double>(), 10.0);
  EXPECT_TRUE(fs::exists(c.out / "labels.png"));
  EXPECT_TRUE(fs::exists(c.out / "comparison.png"));

  // On a 2x grid (with the support and a rim on that grid) the labels come
  // back on the segmentation's grid.
  std::ofstream(scene) << R"({"recon": {"grid_refinement": 2, "categorical": {"iterations": 150}},
                              "beam_hardening": false, "support": {"rim_mm": 1.0}})";
  c.out = dir_ / "seg_refined";
  run_reconstruct_htc2022(c);
  const auto refined = storage::read_label_tiff(c.out / "labels.tif");
  ASSERT_EQ(refined.labels.size(), labels_.size());
  EXPECT_GT(recon::matthews_correlation(refined.labels, labels_), 0.8);

  c.out = dir_ / "seg_no_truth";
  c.no_truth = true;
  run_reconstruct_htc2022(c);
  EXPECT_FALSE(read_json(c.out / "summary.json").contains("mcc"));
  EXPECT_FALSE(fs::exists(c.out / "comparison.png"));

  c.no_truth = false;
  c.truth = dir_ / "missing_seg.mat";
  EXPECT_THROW(run_reconstruct_htc2022(c), std::invalid_argument);
  c.truth.reset();
  c.volume_size = kN + 8;  // the segmentation is kN^2
  c.out = dir_ / "seg_wrong_grid";
  EXPECT_THROW(run_reconstruct_htc2022(c), std::invalid_argument);
  EXPECT_FALSE(fs::exists(c.out / "labels.tif"));
}

TEST_F(RealDataCommands, SceneConfigShippedEqualsBuiltIn) {
  const char* source = std::getenv("DXCT_SOURCE_DIR");
  ASSERT_NE(source, nullptr);
  const Htc2022Scene shipped = load_htc2022_scene(fs::path(source) / "configs/htc2022.json");
  EXPECT_EQ(to_json(shipped), to_json(Htc2022Scene{}));
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"suport", {}}}), std::invalid_argument);
  // "auto" is dxct reconstruct's; the scene takes a factor.
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"recon", {{"grid_refinement", "auto"}}}}), std::invalid_argument);
  // What its runs would not apply is refused, not ignored.
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"recon", {{"preprocessing", {{"bin", 2}}}}}}),
               std::invalid_argument);
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"recon", {{"refinement", {{"tv_factor", 1.0}}}}}}),
               std::invalid_argument);
  EXPECT_NO_THROW(parse_htc2022_scene(nlohmann::json{{"recon", {{"preprocessing", {{"weights", "transmission"}}}}}}));
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"support", {{"edge_tau", -1}}}}), std::invalid_argument);
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"recon", {{"categorical", {{"tv_weight", "x"}}}}}}),
               std::invalid_argument);
  EXPECT_EQ(parse_htc2022_scene(nlohmann::json{{"init", "tvr-dart"}}).init, "tvr-dart");
  EXPECT_THROW(parse_htc2022_scene(nlohmann::json{{"init", "disc"}}), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::apps
