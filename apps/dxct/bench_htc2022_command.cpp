#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <spdlog/spdlog.h>

#include "apps/dxct/htc2022_scene.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/outputs.h"
#include "apps/dxct/real_data_commands.h"
#include "recon/metrics/mcc.h"
#include "recon/metrics/metrics.h"
#include "storage/atomic_file.h"

namespace dxct::apps {

namespace {

namespace fs = std::filesystem;

struct BenchObject {
  std::string id;       // ta, 01a, ...
  bool test = false;    // a test object: its official limited sinogram
  fs::path sinogram;    // *_full.mat or *_limited.mat
  fs::path segmentation;
};

// htc2022_<id>_full.mat (training, when no limited file of the same id
// exists) and htc2022_<id>_limited.mat (test), each with its segmentation.
std::vector<BenchObject> find_objects(const fs::path& dir) {
  if (!fs::is_directory(dir)) throw std::invalid_argument("'" + dir.string() + "' is not a folder");
  std::vector<fs::path> files;
  for (const auto& sub : {dir, dir / "training", dir / "test"}) {
    if (!fs::is_directory(sub)) continue;
    for (const auto& e : fs::directory_iterator(sub)) {
      if (e.is_regular_file() && e.path().extension() == ".mat") files.push_back(e.path());
    }
  }
  std::sort(files.begin(), files.end());
  std::map<std::string, BenchObject> found;
  auto id_of = [](const std::string& stem, const std::string& suffix) -> std::string {
    const std::string prefix = "htc2022_";
    if (stem.rfind(prefix, 0) != 0 || stem.size() <= prefix.size() + suffix.size()) return "";
    if (stem.compare(stem.size() - suffix.size(), suffix.size(), suffix) != 0) return "";
    return stem.substr(prefix.size(), stem.size() - prefix.size() - suffix.size());
  };
  for (const auto& f : files) {
    const std::string stem = f.stem().string();
    for (const bool limited : {true, false}) {
      const std::string id = id_of(stem, limited ? "_limited" : "_full");
      if (id.empty()) continue;
      const auto seg = storage::find_htc2022_segmentation(f);
      if (!seg) {
        spdlog::warn("{}: no official segmentation next to it; skipped", f.string());
        continue;
      }
      auto it = found.find(id);
      if (it != found.end() && it->second.test) continue;  // a limited file wins
      found[id] = BenchObject{id, limited, f, *seg};
    }
  }
  std::vector<BenchObject> out;
  for (auto& [id, o] : found) out.push_back(o);
  return out;
}

// segmentation | truth | errors (red: air taken for acrylic, blue: missed).
cv::Mat comparison_image(const std::vector<uint8_t>& seg, const std::vector<uint8_t>& truth, int64_t n) {
  const int s = static_cast<int>(n), gap = 8;
  cv::Mat out(s, 3 * s + 2 * gap, CV_8UC3, cv::Scalar(128, 128, 128));
  for (int i = 0; i < s; ++i) {
    for (int j = 0; j < s; ++j) {
      const bool p = seg[i * n + j] != 0, t = truth[i * n + j] != 0;
      out.at<cv::Vec3b>(i, j) = p ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
      out.at<cv::Vec3b>(i, s + gap + j) = t ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
      cv::Vec3b e = t ? cv::Vec3b(90, 90, 90) : cv::Vec3b(0, 0, 0);
      if (p && !t) e = cv::Vec3b(0, 0, 255);
      if (!p && t) e = cv::Vec3b(255, 128, 0);
      out.at<cv::Vec3b>(i, 2 * (s + gap) + j) = e;
    }
  }
  return out;
}

// The indices of every projection in the file (a test object's official arc).
std::vector<int64_t> every_view(const storage::Htc2022Sinogram& data) {
  std::vector<int64_t> all(static_cast<size_t>(data.angles));
  std::iota(all.begin(), all.end(), int64_t{0});
  return all;
}

void write_png(const fs::path& path, const cv::Mat& image) {
  storage::write_atomic(path, [&](const fs::path& tmp) {
    if (!cv::imwrite(tmp.string(), image)) throw std::runtime_error("PNG encoder failed");
  });
}

std::string fmt(double v, int digits = 3) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// The CIL entry's published MCC on the training phantoms (issue 5).
double cil_anchor(const std::string& id, double arc) {
  static const std::map<std::string, std::map<int, double>> anchors{
      {"ta", {{90, 0.988}, {60, 0.963}, {30, 0.916}}},
      {"tb", {{90, 0.933}, {60, 0.892}, {30, 0.785}}},
      {"tc", {{90, 0.956}, {60, 0.918}, {30, 0.830}}},
      {"td", {{90, 0.967}, {60, 0.960}, {30, 0.940}}}};
  const auto it = anchors.find(id);
  if (it == anchors.end()) return std::nan("");
  const auto a = it->second.find(static_cast<int>(std::lround(arc)));
  return a == it->second.end() ? std::nan("") : a->second;
}

struct Row {
  std::string id;
  bool test;
  double arc, start;
  int64_t views;
  double mcc, accuracy, seconds;
  int iterations;
  std::optional<recon::DiscFit> disc;
};

}  // namespace

void run_bench_htc2022(const BenchHtc2022Command& c) {
  Htc2022Scene scene = c.scene ? load_htc2022_scene(*c.scene) : Htc2022Scene{};
  if (c.iterations) {
    if (*c.iterations < 0) throw std::invalid_argument("--iterations must be >= 0");
    scene.recon.categorical.iterations = *c.iterations;
    scene.recon.sirt.iterations = *c.iterations;
    scene.recon.dart.dart_iterations = *c.iterations;
  }
  if (c.beam_hardening) scene.beam_hardening = *c.beam_hardening;
  if (c.support) scene.support = *c.support;
  if (c.rim_mm) scene.support_rim_mm = *c.rim_mm;
  const storage::MaterialFile materials =
      c.materials ? storage::read_material_file(*c.materials) : storage::htc2022_builtin_materials();
  std::vector<double> arcs = c.arcs, starts = c.starts;
  if (arcs.empty()) arcs = c.quick ? std::vector<double>{90, 60, 30} : std::vector<double>{90, 80, 70, 60, 50, 40, 30};
  if (starts.empty()) starts = c.quick ? std::vector<double>{0} : std::vector<double>{0, 90, 180, 270};
  for (double a : arcs) {
    if (!(a > 0 && a <= 360)) throw std::invalid_argument("--arcs must be in (0, 360], found " + fmt(a, 1));
  }
  std::vector<std::string> wanted = c.objects;
  if (wanted.empty() && c.quick) wanted = {"ta", "tb", "tc", "td"};
  std::vector<BenchObject> objects = find_objects(c.data);
  if (!wanted.empty()) {
    std::vector<BenchObject> kept;
    for (const auto& w : wanted) {
      const auto it = std::find_if(objects.begin(), objects.end(), [&](const BenchObject& o) { return o.id == w; });
      if (it == objects.end()) throw std::invalid_argument("object '" + w + "' not found in '" + c.data.string() + "'");
      kept.push_back(*it);
    }
    objects = kept;
  }
  if (objects.empty()) throw std::invalid_argument("no HTC2022 objects found in '" + c.data.string() + "'");
  if (c.no_test || c.quick) {
    objects.erase(std::remove_if(objects.begin(), objects.end(), [](const BenchObject& o) { return o.test; }),
                  objects.end());
    if (objects.empty()) {
      throw std::invalid_argument("every object chosen is a test object, which " +
                                  std::string(c.quick ? "--quick" : "--no-test") +
                                  " leaves out; name training objects (ta, tb, tc, td) or drop that flag");
    }
  }
  fs::create_directories(c.out / "images");

  std::vector<Row> rows;
  std::ostringstream csv;
  csv << "object,set,arc_deg,start_deg,views,method,mcc,accuracy,seconds,iterations,disc_cx_mm,disc_cy_mm,"
         "disc_radius_mm\n";
  // This bench's settings and an empty table first, and an earlier run's
  // results.md out: an interrupted run leaves its own rows beside its own
  // scene, never an earlier run's.
  storage::write_text_atomic(c.out / "scene.json", to_json(scene).dump(2) + "\n");
  storage::write_text_atomic(c.out / "results.csv", csv.str());
  std::error_code stale;
  fs::remove(c.out / "results.md", stale);
  if (stale) throw std::runtime_error("cannot remove the earlier '" + (c.out / "results.md").string() + "': " + stale.message());
  for (const auto& o : objects) {
    const storage::Htc2022Sinogram data = storage::read_htc2022_sinogram(o.sinogram);
    const storage::LabelImage truth = storage::read_mat_labels(o.segmentation);
    if (truth.ny != truth.nx) throw std::invalid_argument("'" + o.segmentation.string() + "' is not square");
    std::vector<std::pair<double, std::vector<int64_t>>> runs;  // (start, indices) per arc
    std::vector<double> run_arcs;
    if (o.test) {
      const std::vector<int64_t> all = every_view(data);
      const auto [lo, hi] = std::minmax_element(data.angles_deg.begin(), data.angles_deg.end());
      runs.push_back({*lo, all});
      run_arcs.push_back(*hi - *lo);
    } else {
      for (double arc : arcs) {
        for (double start : starts) {
          auto idx = arc_indices(data.angles_deg, start, arc);
          if (idx.size() < 2) {
            spdlog::warn("{}: no views in [{}, {}] degrees; skipped", o.id, start, start + arc);
            continue;
          }
          runs.push_back({start, idx});
          run_arcs.push_back(arc);
        }
      }
    }
    for (size_t r = 0; r < runs.size(); ++r) {
      const auto& [start, idx] = runs[r];
      const double arc = run_arcs[r];
      const Htc2022Run run = reconstruct_htc2022(data, idx, materials, scene, c.method, truth.ny);
      Row row{o.id, o.test, arc, start, static_cast<int64_t>(idx.size()),
              recon::matthews_correlation(run.labels, truth.labels),
              recon::score_segmentation(run.labels, truth.labels, 256).accuracy, run.seconds, run.iterations,
              run.disc};
      rows.push_back(row);
      spdlog::info("{} {} deg from {} ({} views): MCC {:.4f}, accuracy {:.2f}%, {:.1f} s", o.id, arc, start,
                   idx.size(), row.mcc, 100 * row.accuracy, row.seconds);
      csv << o.id << "," << (o.test ? "test" : "training") << "," << fmt(arc, 1) << "," << fmt(start, 1) << ","
          << idx.size() << "," << c.method << "," << fmt(row.mcc, 5) << "," << fmt(row.accuracy, 5) << ","
          << fmt(row.seconds, 2) << "," << row.iterations << ","
          << (run.disc ? fmt(run.disc->cx_mm, 3) : "") << "," << (run.disc ? fmt(run.disc->cy_mm, 3) : "") << ","
          << (run.disc ? fmt(run.disc->radius_mm, 3) : "") << "\n";
      char name[96];
      std::snprintf(name, sizeof name, "%s_%03d_%03d.png", o.id.c_str(), static_cast<int>(std::lround(arc)),
                    static_cast<int>(std::lround(start)));
      write_png(c.out / "images" / name, comparison_image(run.labels, truth.labels, truth.ny));
      // After every run, so that a failure or Ctrl-C later keeps what was measured.
      storage::write_text_atomic(c.out / "results.csv", csv.str());
    }
  }

  // Table: mean MCC over the start angles per object and arc, the CIL
  // anchor beside it where published.
  std::ostringstream md;
  md << "# HTC2022 benchmark (" << c.method << ")\n\n";
  md << "MCC of the binary segmentation against the official one; training objects: mean over start angles {";
  for (size_t i = 0; i < starts.size(); ++i) md << (i ? ", " : "") << fmt(starts[i], 0);
  md << "} degrees; (CIL: the best model-based challenge entry).\n\n";
  md << "| object | set |";
  std::vector<double> table_arcs;
  for (const auto& r : rows) {
    if (std::find(table_arcs.begin(), table_arcs.end(), r.arc) == table_arcs.end()) table_arcs.push_back(r.arc);
  }
  std::sort(table_arcs.rbegin(), table_arcs.rend());
  for (double a : table_arcs) md << " " << fmt(a, 0) << " deg |";
  md << " mean s per run |\n|---|---|";
  for (size_t i = 0; i < table_arcs.size(); ++i) md << "---|";
  md << "---|\n";
  std::vector<std::string> ids;
  for (const auto& r : rows) {
    if (std::find(ids.begin(), ids.end(), r.id) == ids.end()) ids.push_back(r.id);
  }
  std::map<double, std::pair<double, int>> level_sum;  // arc -> (sum of object means, objects)
  for (const auto& id : ids) {
    bool test = false;
    double seconds = 0;
    int n_all = 0;
    md << "| " << id << " |";
    std::ostringstream cells;
    for (double a : table_arcs) {
      double sum = 0;
      int n = 0;
      for (const auto& r : rows) {
        if (r.id == id && r.arc == a) {
          sum += r.mcc;
          ++n;
          seconds += r.seconds;
          ++n_all;
          test = r.test;
        }
      }
      if (n == 0) {
        cells << " |";
        continue;
      }
      const double mean = sum / n;
      if (!test && id != "solid_disc") {
        level_sum[a].first += mean;
        level_sum[a].second += 1;
      }
      cells << " " << fmt(mean, 3);
      const double anchor = cil_anchor(id, a);
      if (!std::isnan(anchor)) cells << " (CIL " << fmt(anchor, 3) << ")";
      cells << " |";
    }
    md << (test ? " test |" : " training |") << cells.str() << " " << fmt(n_all ? seconds / n_all : 0, 1) << " |\n";
  }
  if (!level_sum.empty()) {
    md << "| sum, training phantoms | |";
    for (double a : table_arcs) {
      const auto it = level_sum.find(a);
      md << " " << (it == level_sum.end() ? "" : fmt(it->second.first, 3) + " (" + std::to_string(it->second.second) + ")")
         << " |";
    }
    md << " |\n";
  }
  md << "\nScene: `" << to_json(scene).dump() << "`\n";
  storage::write_text_atomic(c.out / "results.md", md.str());
  spdlog::info("wrote {} runs to {}", rows.size(), (c.out / "results.csv").string());
}

void run_reconstruct_htc2022(const ReconstructHtc2022Command& c) {
  const Htc2022Scene scene = c.scene ? load_htc2022_scene(*c.scene) : Htc2022Scene{};
  const storage::MaterialFile materials =
      c.materials ? storage::read_material_file(*c.materials) : storage::htc2022_builtin_materials();
  if (c.volume_size < 16) throw std::invalid_argument("--volume must be at least 16");
  const storage::Htc2022Sinogram data = storage::read_htc2022_sinogram(c.input);
  std::optional<storage::LabelImage> truth;
  if (!c.no_truth) {
    const std::optional<fs::path> seg = c.truth ? c.truth : storage::find_htc2022_segmentation(c.input);
    if (c.truth && !fs::exists(*c.truth)) {
      throw std::invalid_argument("segmentation '" + c.truth->string() + "' does not exist");
    }
    if (seg && fs::exists(*seg)) {
      truth = storage::read_mat_labels(*seg);
      if (truth->ny != c.volume_size || truth->nx != c.volume_size) {
        throw std::invalid_argument("segmentation '" + seg->string() + "' is " + std::to_string(truth->ny) +
                                    " x " + std::to_string(truth->nx) + ", the grid " +
                                    std::to_string(c.volume_size) + "^2; pass --volume " +
                                    std::to_string(truth->ny) + " or --no-truth");
      }
    }
  }
  check_output_folder(c.out);
  const Htc2022Run run = reconstruct_htc2022(data, every_view(data), materials, scene, c.method, c.volume_size);

  ResultFolder result(c.out);
  write_labels_tiff(result.staging() / "labels.tif", run.labels, run.volume);
  write_label_previews(result.staging(), run.labels, run.volume, static_cast<int>(materials.materials.size()));
  const auto [lo, hi] = std::minmax_element(data.angles_deg.begin(), data.angles_deg.end());
  nlohmann::json summary{{"input", c.input.string()},
                         {"method", c.method},
                         {"views", data.angles},
                         {"first_angle_deg", *lo},
                         {"last_angle_deg", *hi},
                         {"grid", c.volume_size},
                         {"seconds", run.seconds},
                         {"iterations", run.iterations},
                         {"scene", to_json(scene)}};
  if (run.start) summary["start"] = start_json(*run.start);
  if (run.disc) {
    summary["disc"] = {{"cx_mm", run.disc->cx_mm}, {"cy_mm", run.disc->cy_mm}, {"radius_mm", run.disc->radius_mm}};
  }
  if (truth) {
    const double mcc = recon::matthews_correlation(run.labels, truth->labels);
    summary["mcc"] = mcc;
    summary["accuracy"] = recon::score_segmentation(run.labels, truth->labels, 256).accuracy;
    write_png(result.staging() / "comparison.png", comparison_image(run.labels, truth->labels, c.volume_size));
    spdlog::info("{}: {} views ({}-{} deg), MCC {:.4f} against the official segmentation, {:.1f} s",
                 c.input.filename().string(), data.angles, *lo, *hi, mcc, run.seconds);
  } else {
    spdlog::info("{}: {} views ({}-{} deg) segmented in {:.1f} s (no segmentation to score against)",
                 c.input.filename().string(), data.angles, *lo, *hi, run.seconds);
  }
  storage::write_text_atomic(result.staging() / "summary.json", summary.dump(2) + "\n");
  result.commit();
}

}  // namespace dxct::apps
