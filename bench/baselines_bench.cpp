// Accuracy and wall-clock time of the baselines (SIRT, DART, TVR-DART, the
// Fig. 4 design-space baselines) against the categorical method on a 2D
// phantom of acquisition/simulation (mixed pattern, 5 evenly spaced
// materials, mu_max 0.04/mm), parallel beam, golden-ratio angles, noise-free,
// cached-matrix projector. Prints CSV: method,n_proj,accuracy,mean_iou,seconds,iterations.
// Usage: dxct_baselines_bench [size=128] [views=20,45] [methods=all|name,name]
//                             [overrides, e.g. tv=0.05,it=2000,lr=0.02,k=8,w=0.1]
// Overrides apply to every method that has the option: tv = tv_weight,
// it = iterations (not SIRT/DART), lr = learning_rate, k = TVR-DART sharpness,
// w = entropy_weight / discretization_weight, tend = Gumbel temperature_end.
#include <chrono>
#include <cstdio>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <ATen/ATen.h>

#include "acquisition/simulation/angles.h"
#include "acquisition/simulation/phantom.h"
#include "recon/metrics/metrics.h"
#include "recon/projector/cpu_matrix_projector.h"
#include "recon/solvers/categorical_solver.h"
#include "recon/solvers/continuous_multilabeling_solver.h"
#include "recon/solvers/continuous_rounding_solver.h"
#include "recon/solvers/dart_solver.h"
#include "recon/solvers/entropy_relaxation_solver.h"
#include "recon/solvers/gumbel_softmax_solver.h"
#include "recon/solvers/sirt_solver.h"
#include "recon/solvers/tvr_dart_solver.h"

using namespace dxct;
using namespace dxct::recon;

namespace {

std::vector<int> parse_ints(const std::string& s) {
  std::vector<int> v;
  std::stringstream ss(s);
  for (std::string t; std::getline(ss, t, ',');) v.push_back(std::stoi(t));
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  const int64_t size = argc > 1 ? std::stoll(argv[1]) : 128;
  const std::vector<int> views = parse_ints(argc > 2 ? argv[2] : "20,45");
  const std::string only = argc > 3 ? std::string(",") + argv[3] + "," : ",all,";
  const int materials = 5;
  acquisition::PhantomOptions po;
  po.size = size;
  po.materials = materials;
  const std::vector<uint8_t> truth = acquisition::make_phantom_2d(po);
  std::vector<double> mu;
  for (int k = 0; k < materials; ++k) mu.push_back(0.04 * k / (materials - 1));
  std::vector<float> mu_f(mu.begin(), mu.end());
  std::vector<int64_t> truth_l(truth.begin(), truth.end());
  const at::Tensor truth_t = at::tensor(truth_l, at::kLong);

  std::map<std::string, double> ov;
  if (argc > 4) {
    std::stringstream ss(argv[4]);
    for (std::string t; std::getline(ss, t, ',');) {
      const auto eq = t.find('=');
      ov[t.substr(0, eq)] = std::stod(t.substr(eq + 1));
    }
  }
  auto set = [&](const char* key, auto& field) {
    if (ov.count(key)) field = static_cast<std::decay_t<decltype(field)>>(ov.at(key));
  };
  TvrDartOptions tvr;
  set("tv", tvr.tv_weight);
  set("it", tvr.iterations);
  set("k", tvr.sharpness);
  ContinuousRoundingOptions cr;
  set("tv", cr.tv_weight);
  set("it", cr.iterations);
  set("lr", cr.learning_rate);
  EntropyRelaxationOptions er;
  set("tv", er.tv_weight);
  set("it", er.iterations);
  set("lr", er.learning_rate);
  set("w", er.entropy_weight);
  GumbelSoftmaxOptions gs;
  set("tv", gs.tv_weight);
  set("it", gs.iterations);
  set("lr", gs.learning_rate);
  set("tend", gs.temperature_end);
  ContinuousMultilabelingOptions cm;
  set("tv", cm.tv_weight);
  set("it", cm.iterations);
  set("w", cm.discretization_weight);
  CategoricalOptions co;
  set("tv", co.tv_weight);
  set("it", co.iterations);
  set("lr", co.learning_rate);

  using Run = std::function<std::pair<at::Tensor, int>(const Problem&)>;
  const std::vector<std::pair<std::string, Run>> all = {
      {"sirt", [](const Problem& p) { auto r = SirtSolver(p, {}).run(); return std::make_pair(r.labels, r.iterations); }},
      {"dart", [](const Problem& p) { auto r = reconstruct_dart(p, {}); return std::make_pair(r.labels, r.iterations); }},
      {"tvr-dart", [&](const Problem& p) { auto r = reconstruct_tvr_dart(p, tvr); return std::make_pair(r.labels, r.iterations); }},
      {"continuous-rounding", [&](const Problem& p) { auto r = reconstruct_continuous_rounding(p, cr); return std::make_pair(r.labels, r.iterations); }},
      {"entropy-relaxation", [&](const Problem& p) { auto r = reconstruct_entropy_relaxation(p, er); return std::make_pair(r.labels, r.iterations); }},
      {"gumbel-softmax", [&](const Problem& p) { auto r = reconstruct_gumbel_softmax(p, gs); return std::make_pair(r.labels, r.iterations); }},
      {"continuous-multilabeling", [&](const Problem& p) { auto r = reconstruct_continuous_multilabeling(p, cm); return std::make_pair(r.labels, r.iterations); }},
      {"categorical", [&](const Problem& p) { auto r = CategoricalSolver(p, co).run(); return std::make_pair(r.labels, r.iterations); }},
  };
  std::printf("method,n_proj,accuracy,mean_iou,seconds,iterations\n");
  for (int n_views : views) {
    CircularGeometry c;
    c.type = GeometryType::parallel2d;
    c.cols = (3 * size + 1) / 2;
    c.angles_rad = acquisition::golden_ratio_angles(n_views);
    VolumeGeometry v;
    v.ny = v.nx = size;
    CpuMatrixProjector a(expand(c), v);
    Problem p;
    p.projector = &a;
    p.tau = a.forward(at::tensor(mu_f).index_select(0, truth_t)).reshape({-1});
    p.weights = at::ones_like(p.tau);
    p.mu_per_mm = mu;
    for (const auto& [name, run] : all) {
      if (only != ",all," && only.find("," + name + ",") == std::string::npos) continue;
      const auto t0 = std::chrono::steady_clock::now();
      const auto [labels, iterations] = run(p);
      const double seconds =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      const at::Tensor l = labels.reshape({-1}).contiguous();
      const std::vector<uint8_t> pred(l.data_ptr<uint8_t>(), l.data_ptr<uint8_t>() + l.numel());
      const SegmentationScores s = score_segmentation(pred, truth, materials);
      std::printf("%s,%d,%.4f,%.4f,%.2f,%d\n", name.c_str(), n_views, s.accuracy, s.mean_iou,
                  seconds, iterations);
      std::fflush(stdout);
    }
  }
  return 0;
}
