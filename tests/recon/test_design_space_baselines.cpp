// The design-space baselines of the paper's Fig. 4 (continuous + rounding,
// entropy-penalized convex relaxation, Gumbel-Softmax, continuous
// multilabeling) on the shared disc scene: accuracy, a lower objective,
// finite results on hard cases, and option validation.
#include <cmath>
#include <cstdlib>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

#include "recon/solvers/baseline_support.h"
#include "recon/solvers/continuous_multilabeling_solver.h"
#include "recon/solvers/continuous_rounding_solver.h"
#include "recon/solvers/entropy_relaxation_solver.h"
#include "recon/solvers/gumbel_softmax_solver.h"
#include "recon/solvers/sirt_solver.h"
#include "tests/recon/disc_scene.h"
#include "tests/support/verbose.h"

namespace dxct::recon {
namespace {

using test_scenes::accuracy;
using test_scenes::DiscScene;
using test_scenes::golden_angles;
using test_scenes::make_disc_scene;

using test_support::verbose;

// What the tests need from every method.
struct Outcome {
  at::Tensor labels;
  at::Tensor state;  // mu or theta
  std::vector<double> losses;
  int iterations = 0;
  bool finite = true;
};

struct Method {
  std::string name;
  std::function<Outcome(const Problem&, int iterations, const ProgressCallback&)> run;
  int iterations;       // for the accuracy tests
  double min_accuracy;  // on the 32^2, 25 golden views scene
  // On 12 views over 120 degrees: at least SIRT's accuracy (97.7%) less this.
  double arc_margin;
  // Whether the final labels must fit the data better than the SIRT start's
  // thresholded labels (not for the entropy relaxation, which trades data
  // fit for discreteness: the weakness the paper reports).
  bool lowers_label_residual;
};

template <class R>
Outcome outcome(const R& r, const at::Tensor& state) {
  return {r.labels, state, r.loss_history, r.iterations, r.finite};
}

std::vector<Method> methods() {
  return {
      {"continuous_rounding",
       [](const Problem& p, int it, const ProgressCallback& cb) {
         ContinuousRoundingOptions o;
         o.iterations = it;
         const auto r = reconstruct_continuous_rounding(p, o, cb);
         return outcome(r, r.mu);
       },
       400, 0.97, 0.0, true},
      {"entropy_relaxation",
       [](const Problem& p, int it, const ProgressCallback& cb) {
         EntropyRelaxationOptions o;
         o.iterations = it;
         const auto r = reconstruct_entropy_relaxation(p, o, cb);
         return outcome(r, r.theta);
       },
       400, 0.95, 0.09, false},
      {"gumbel_softmax",
       [](const Problem& p, int it, const ProgressCallback& cb) {
         GumbelSoftmaxOptions o;
         o.iterations = it;
         const auto r = reconstruct_gumbel_softmax(p, o, cb);
         return outcome(r, r.theta);
       },
       400, 0.97, 0.0, true},
      {"continuous_multilabeling",
       [](const Problem& p, int it, const ProgressCallback& cb) {
         ContinuousMultilabelingOptions o;
         o.iterations = it;
         const auto r = reconstruct_continuous_multilabeling(p, o, cb);
         return outcome(r, r.theta);
       },
       400, 0.97, 0.0, true},
  };
}

void expect_sane(const Outcome& r, const std::string& name) {
  EXPECT_TRUE(r.finite) << name;
  EXPECT_TRUE(at::isfinite(r.state).all().item<bool>()) << name;
  for (double l : r.losses) ASSERT_TRUE(std::isfinite(l)) << name;
  if (r.state.dim() == 2) {  // theta stays on the simplex
    EXPECT_LT((r.state.sum(1) - 1).abs().max().item<double>(), 1e-4) << name;
    EXPECT_GE(r.state.min().item<double>(), 0.0) << name;
  }
}

// sum_r w_r (A mu(labels) - tau)^2 of a labeling.
double label_residual(const Problem& p, const at::Tensor& labels) {
  const baselines::DataTerm d = baselines::make_data_term(p);
  const at::Tensor x =
      baselines::mu_tensor(p.mu_per_mm).index_select(0, labels.reshape({-1}).to(at::kLong));
  return baselines::residual(d, x);
}

TEST(DesignSpaceBaselines, SegmentTheDiscSceneAndLowerTheirObjective) {
  DiscScene s = make_disc_scene(golden_angles(25), 32, {0.0, 0.02, 0.04}, true);
  const double sirt_acc = accuracy(SirtSolver(s.problem, {}).run().labels, s.truth);
  const at::Tensor start_labels = SirtSolver(s.problem, {50, true}).run().labels;
  const double start_residual = label_residual(s.problem, start_labels);
  for (const Method& m : methods()) {
    const Outcome r = m.run(s.problem, m.iterations, {});
    expect_sane(r, m.name);
    const double acc = accuracy(r.labels, s.truth);
    if (verbose()) {
      std::cout << m.name << " acc " << acc << " (sirt " << sirt_acc << ") loss "
                << r.losses.front() << " -> " << r.losses.back() << " label residual "
                << label_residual(s.problem, r.labels) << " (start " << start_residual << ")\n";
    }
    EXPECT_GE(acc, m.min_accuracy) << m.name;
    EXPECT_EQ(r.iterations, m.iterations) << m.name;
    ASSERT_EQ(static_cast<int>(r.losses.size()), m.iterations) << m.name;
    // The objective (for the scheduled ones: the residual of the labels) goes down.
    EXPECT_LT(r.losses.back(), r.losses.front()) << m.name;
    if (m.lowers_label_residual) {
      EXPECT_LT(label_residual(s.problem, r.labels), start_residual) << m.name;
    }
  }
}

TEST(DesignSpaceBaselines, LimitedAngleAtLeastSirt) {
  DiscScene s = make_disc_scene(test_scenes::arc_angles(12, 120), 32, {0.0, 0.02, 0.04}, true);
  const double sirt_acc = accuracy(SirtSolver(s.problem, {}).run().labels, s.truth);
  for (const Method& m : methods()) {
    const Outcome r = m.run(s.problem, m.iterations, {});
    expect_sane(r, m.name);
    const double acc = accuracy(r.labels, s.truth);
    if (verbose()) std::cout << m.name << " 120 deg acc " << acc << " (sirt " << sirt_acc << ")\n";
    EXPECT_GE(acc, sirt_acc - m.arc_margin) << m.name;
  }
}

TEST(DesignSpaceBaselines, HardCasesStayFinite) {
  for (const Method& m : methods()) {
    {  // Every ray masked: a clear error.
      DiscScene s = make_disc_scene(golden_angles(8), 16, {0.0, 0.02, 0.04}, true);
      s.problem.weights.zero_();
      try {
        m.run(s.problem, 10, {});
        ADD_FAILURE() << m.name << ": expected std::invalid_argument";
      } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("masked"), std::string::npos) << e.what();
      }
    }
    {  // 5 views.
      DiscScene s = make_disc_scene(test_scenes::arc_angles(5, 180), 24, {0.0, 0.02, 0.04}, true);
      const Outcome r = m.run(s.problem, 200, {});
      expect_sane(r, m.name);
      if (verbose()) std::cout << m.name << " 5 views " << accuracy(r.labels, s.truth) << "\n";
      EXPECT_GT(accuracy(r.labels, s.truth), 0.6) << m.name;
    }
    {  // Materials 1% apart.
      DiscScene s =
          make_disc_scene(test_scenes::arc_angles(20, 180), 24, {0.0, 0.0200, 0.0202}, true);
      const Outcome r = m.run(s.problem, 200, {});
      expect_sane(r, m.name);
      if (verbose()) std::cout << m.name << " 1% apart " << accuracy(r.labels, s.truth) << "\n";
      EXPECT_GT(accuracy(r.labels, s.truth), 0.5) << m.name;
    }
  }
}

TEST(DesignSpaceBaselines, ProgressStopsEarly) {
  DiscScene s = make_disc_scene(golden_angles(10), 16, {0.0, 0.02, 0.04}, true);
  for (const Method& m : methods()) {
    int calls = 0;
    const Outcome r = m.run(s.problem, 100, [&](int it, int total) {
      EXPECT_EQ(total, 100);
      EXPECT_EQ(it, calls + 1);
      return ++calls < 3;
    });
    EXPECT_EQ(calls, 3) << m.name;
    EXPECT_EQ(r.iterations, 3) << m.name;
  }
}

template <class O>
void expect_bad(const O& o, const std::string& name) {
  try {
    o.validate();
    ADD_FAILURE() << "expected a failure for " << name;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
  }
}

TEST(DesignSpaceBaselines, ValidateNamesTheBadOption) {
  {
    ContinuousRoundingOptions o;
    EXPECT_NO_THROW(o.validate());
    o.learning_rate = 0;
    expect_bad(o, "continuous_rounding.learning_rate");
    o = {};
    o.tv_weight = NAN;
    expect_bad(o, "tv_weight");
    o = {};
    o.tv_epsilon = 0;
    expect_bad(o, "tv_epsilon");
    o = {};
    o.iterations = -1;
    expect_bad(o, "iterations");
    o = {};
    o.init_sirt_iterations = -2;
    expect_bad(o, "init_sirt_iterations");
  }
  {
    EntropyRelaxationOptions o;
    EXPECT_NO_THROW(o.validate());
    o.entropy_weight = -1;
    expect_bad(o, "entropy_relaxation.entropy_weight");
    o = {};
    o.entropy_ramp = 0;
    expect_bad(o, "entropy_ramp");
    o = {};
    o.learning_rate = -1;
    expect_bad(o, "learning_rate");
  }
  {
    GumbelSoftmaxOptions o;
    EXPECT_NO_THROW(o.validate());
    o.temperature_start = 0;
    expect_bad(o, "gumbel_softmax.temperature_start");
    o = {};
    o.temperature_end = 2 * o.temperature_start;
    expect_bad(o, "temperature_end");
    o = {};
    o.tv_weight = -1;
    expect_bad(o, "tv_weight");
  }
  {
    ContinuousMultilabelingOptions o;
    EXPECT_NO_THROW(o.validate());
    o.discretization_weight = -1;
    expect_bad(o, "continuous_multilabeling.discretization_weight");
    o = {};
    o.discretization_ramp = 1.5;
    expect_bad(o, "discretization_ramp");
    o = {};
    o.step_scale = 0;
    expect_bad(o, "step_scale");
  }
}

TEST(DesignSpaceBaselines, GumbelTemperatureAnnealsGeometrically) {
  GumbelSoftmaxOptions o;
  o.iterations = 101;
  o.temperature_start = 1.0;
  o.temperature_end = 0.01;
  EXPECT_NEAR(gumbel_temperature(o, 0), 1.0, 1e-12);
  EXPECT_NEAR(gumbel_temperature(o, 50), 0.1, 1e-12);
  EXPECT_NEAR(gumbel_temperature(o, 100), 0.01, 1e-12);
}

TEST(DesignSpaceBaselines, TotalVariationMatchesItsDefinition) {
  // A step of height 1 across a 4 x 4 grid: 4 edges of |grad| = 1.
  VolumeGeometry v;
  v.ny = v.nx = 4;
  at::Tensor f = at::zeros({16}, at::kFloat);
  f.reshape({4, 4}).slice(1, 2).fill_(1.0);
  EXPECT_NEAR(baselines::smoothed_tv(f, v, 1e-6).item<double>(), 4.0, 1e-4);
  EXPECT_NEAR(baselines::huber_tv(f, v, 1e-4).item<double>(), 4.0 * (1 - 0.5e-4), 1e-5);
  // Below eps the Huber norm is quadratic.
  EXPECT_NEAR(baselines::huber_tv(f * 1e-5, v, 1e-4).item<double>(), 4 * 1e-10 / 2e-4, 1e-9);
}

TEST(DesignSpaceBaselines, DataLossGradientIsTheBackProjection) {
  // d/dx s sum_r w_r (A x - tau)_r^2 = 2 s A^T (w o e), through autograd.
  DiscScene s = make_disc_scene(golden_angles(6), 12, {0.0, 0.02, 0.04}, true);
  s.problem.weights = at::rand_like(s.problem.weights);
  const baselines::DataTerm d = baselines::make_data_term(s.problem);
  at::Tensor x = (0.04 * at::rand({144}, at::kFloat)).set_requires_grad(true);
  const at::Tensor loss = baselines::data_loss(d, x);
  loss.backward();
  const at::Tensor e = s.projector->forward(x.detach()).reshape({-1}) - d.problem.tau;
  const at::Tensor expected = 2.0 * d.scale * s.projector->back(d.problem.weights * e).reshape({-1});
  EXPECT_LT((x.grad() - expected).abs().max().item<double>(),
            1e-4 * expected.abs().max().item<double>());
  EXPECT_NEAR(loss.item<double>(), d.scale * baselines::residual(d, x), 1e-4 * loss.item<double>());
}

TEST(DesignSpaceBaselines, AdamLoopStopsAtANonFiniteObjective) {
  at::Tensor p = at::zeros({3}, at::kFloat);
  at::Tensor kept;
  baselines::AdamLoopOptions o;
  o.iterations = 10;
  o.learning_rate = 0.1;
  const auto r = baselines::adam_loop(
      p,
      [&](const at::Tensor& x, int it) {
        if (it == 2) kept = x.detach().clone();  // the last finite state
        if (it == 3) return (x * NAN).sum();
        return ((x - 1) * (x - 1)).sum();
      },
      {}, o, {});
  EXPECT_FALSE(r.finite);
  EXPECT_EQ(r.iterations, 3);
  EXPECT_EQ(r.losses.size(), 3u);
  EXPECT_TRUE(at::isfinite(p).all().item<bool>());
  EXPECT_TRUE(at::allclose(p, kept));
  EXPECT_LT(r.losses.back(), r.losses.front());
}

}  // namespace
}  // namespace dxct::recon
