// dxct bench on tiny grids: every figure's files, the results.csv columns
// other programs read, and the ranking the paper reports on an easy case.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "apps/dxct/commands.h"
#include "apps/dxct/methods.h"
#include "apps/dxct/recon_config.h"
#include "recon/projector/projector.h"
#include "tests/support/expect_throw.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;

class Bench : public test_support::TempDirTest {
 protected:
  BenchCommand tiny() {
    BenchCommand c;
    c.out = dir_ / "bench";
    c.size_2d = 32;
    c.size_3d = 16;
    c.views_2d = {48};
    c.views_3d = {12};
    c.fig5_iterations = 40;
    return c;
  }
  static std::vector<std::vector<std::string>> read_csv(const fs::path& path) {
    std::ifstream in(path);
    std::vector<std::vector<std::string>> rows;
    for (std::string line; std::getline(in, line);) {
      std::vector<std::string> cells;
      std::stringstream ss(line);
      for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
      rows.push_back(cells);
    }
    return rows;
  }
};

TEST_F(Bench, Figure7WritesResultsForEveryScenarioAndMethod) {
  BenchCommand c = tiny();
  c.figures = {"7"};
  c.methods = {"categorical", "sirt"};
  // The phantoms' finest features are one voxel wide on a 32^2 grid, where
  // the shipped TV weight (tuned on 128^2 and up) erases them.
  c.config = dir_ / "config.json";
  std::ofstream(*c.config) << R"({"categorical": {"tv_weight": 0.01}})";
  run_bench(c);
  const auto rows = read_csv(c.out / "results.csv");
  ASSERT_FALSE(rows.empty());
  const std::vector<std::string> first{"scenario", "method", "n_proj", "accuracy", "mean_iou", "seconds"};
  ASSERT_GE(rows[0].size(), first.size());
  for (size_t k = 0; k < first.size(); ++k) EXPECT_EQ(rows[0][k], first[k]);
  ASSERT_EQ(rows.size(), 1u + 2 * 4 * 2);  // header + {2D, 3D} x 4 scenarios x 2 methods
  std::map<std::string, double> accuracy;
  for (size_t r = 1; r < rows.size(); ++r) {
    const double a = std::stod(rows[r][3]), iou = std::stod(rows[r][4]);
    EXPECT_GE(a, 0.0);
    EXPECT_LE(a, 1.0);
    EXPECT_LE(iou, 1.0);
    EXPECT_GT(std::stod(rows[r][5]), 0.0);
    accuracy[rows[r][0] + "/" + rows[r][1]] = a;
  }
  for (const char* s : {"full360-2d", "limited120-2d", "limited90-2d", "poisson-2d", "full360-3d",
                        "limited120-3d", "limited90-3d", "poisson-3d"}) {
    EXPECT_TRUE(accuracy.count(std::string(s) + "/categorical")) << s;
    EXPECT_TRUE(fs::exists(c.out / ("fig7_" + std::string(s) + ".png"))) << s;
  }
  EXPECT_GT(accuracy["full360-2d/categorical"], accuracy["full360-2d/sirt"]);
  EXPECT_GT(accuracy["full360-2d/categorical"], 0.93);
  EXPECT_TRUE(fs::exists(c.out / "results.md"));
}

TEST_F(Bench, Figures11And4And5) {
  BenchCommand c = tiny();
  c.figures = {"11", "4", "5"};
  c.dims = {2};
  run_bench(c);
  const auto rows = read_csv(c.out / "results.csv");
  int fig11 = 0, fig4 = 0;
  for (const auto& r : rows) {
    fig11 += r.size() > 7 && r[7] == "fig11";
    fig4 += r.size() > 7 && r[7] == "fig4";
  }
  EXPECT_EQ(fig11, 5 + 3 * 4);  // categorical at five budgets, the other three methods at four
  ASSERT_EQ(rows[0].size(), 12u);
  EXPECT_EQ(rows[0][11], "budget");
  for (const auto& r : rows) {
    if (r.size() < 8 || r[7] != "fig11") continue;
    ASSERT_EQ(r.size(), 12u);  // the budget is given; a run may take fewer steps
    EXPECT_LE(std::stoi(r[6]), std::stoi(r[11]));
  }
  EXPECT_EQ(fig4, 8);       // four baselines and four categorical variants at one count
  // Every formulation is given the categorical iteration budget.
  const int budget = ReconConfig{}.categorical.iterations;
  for (const auto& r : rows) {
    if (r.size() < 8 || r[7] != "fig4") continue;
    EXPECT_LE(std::stoi(r[6]), budget) << r[1];
    if (r[1] == "continuous-rounding" || r[1] == "gumbel-softmax") {
      EXPECT_EQ(std::stoi(r[6]), budget) << r[1];
    }
  }
  for (const char* f : {"fig11_limited120-2d.png", "fig4j_accuracy.png", "fig4j_iou.png", "fig5_loss.png",
                        "fig5_accuracy.png", "convergence.csv"}) {
    EXPECT_TRUE(fs::exists(c.out / f)) << f;
  }
  // 4 simplex strategies x 3 optimizers, each from iteration 1.
  const auto conv = read_csv(c.out / "convergence.csv");
  int starts = 0;
  for (const auto& r : conv) starts += r.size() > 2 && r[2] == "1";
  EXPECT_EQ(starts, 12);
  // Each strategy at the config's learning rate or a third or a tenth of
  // it: here every one descends at the config's rate, so that is kept.
  const double lr = ReconConfig{}.categorical.learning_rate;  // tiny() runs the built-in defaults
  std::map<std::string, std::pair<double, double>> first_last;
  for (size_t i = 1; i < conv.size(); ++i) {
    const auto& r = conv[i];
    ASSERT_EQ(r.size(), 7u);
    const double rate = std::stod(r[6]);
    EXPECT_NEAR(rate, lr, 1e-5 * lr) << r[0] << " + " << r[1];
    auto& fl = first_last[r[0] + "+" + r[1]];
    if (r[2] == "1") fl.first = std::stod(r[3]);
    fl.second = std::stod(r[3]);
  }
  ASSERT_EQ(first_last.size(), 12u);
  for (const auto& [name, fl] : first_last) EXPECT_LE(fl.second, fl.first) << name;
}

// Figs. 4 and 5 compare formulations and optimizers from the SIRT start even
// when the config starts the categorical runs from TVR-DART (Fig. 7's).
TEST_F(Bench, Figure5RunsFromTheSirtStartWhateverTheConfigsStart) {
  auto convergence_with = [&](const std::string& init) {
    BenchCommand c = tiny();
    c.figures = {"5"};
    c.dims = {2};
    c.out = dir_ / ("bench_" + init);
    c.config = dir_ / (init + ".json");
    std::ofstream(*c.config) << R"({"categorical": {"init": ")" << init << R"("}})";
    run_bench(c);
    auto rows = read_csv(c.out / "convergence.csv");
    for (auto& r : rows) r.resize(std::min<size_t>(r.size(), 5));  // drop the seconds
    return rows;
  };
  const auto sirt = convergence_with("sirt");
  ASSERT_GT(sirt.size(), 12u);
  EXPECT_EQ(convergence_with("tvr-dart"), sirt);
  EXPECT_NE(convergence_with("uniform"), sirt);  // other starts are the config's
}

// A learning rate at which plain SGD diverges: Fig. 5 takes a third of it.
TEST_F(Bench, Figure5LowersALearningRateThatDiverges) {
  BenchCommand c = tiny();
  c.figures = {"5"};
  c.dims = {2};
  c.config = dir_ / "fast.json";
  std::ofstream(*c.config) << R"({"categorical": {"learning_rate": 0.3}})";
  run_bench(c);
  double first = 0, last = 0, rate = 0;
  for (const auto& r : read_csv(c.out / "convergence.csv")) {
    if (r.size() < 7 || r[0] != "modified-natural" || r[1] != "sgd") continue;
    if (r[2] == "1") first = std::stod(r[3]);
    last = std::stod(r[3]);
    rate = std::stod(r[6]);
  }
  EXPECT_NEAR(rate, 0.1, 1e-6);
  EXPECT_LT(last, first);
}

// --seeds: a results.csv row per phantom, results.md the mean of each cell
// and the seed where the categorical method does worst.
TEST_F(Bench, Figure7OnSeveralPhantomsTablesTheirMean) {
  BenchCommand c = tiny();
  c.figures = {"7"};
  c.dims = {2};
  c.methods = {"categorical", "sirt"};
  c.seeds = {5, 6};
  c.config = dir_ / "config.json";
  // The two phantoms' categorical runs stop after different step counts
  // (their labels settle at different times): one mean cell all the same.
  std::ofstream(*c.config) << R"({"categorical": {"tv_weight": 0.01, "iterations": 1000, "stable_label_steps": 50}})";
  run_bench(c);
  const auto rows = read_csv(c.out / "results.csv");
  ASSERT_EQ(rows.size(), 1u + 4 * 2 * 2);  // header + 4 scenarios x 2 seeds x 2 methods
  std::map<std::string, double> by_seed;   // "scenario/method/seed" -> accuracy
  std::map<std::string, std::string> steps;  // the same -> iterations
  for (size_t r = 1; r < rows.size(); ++r) {
    by_seed[rows[r][0] + "/" + rows[r][1] + "/" + rows[r][10]] = std::stod(rows[r][3]);
    steps[rows[r][0] + "/" + rows[r][1] + "/" + rows[r][10]] = rows[r][6];
  }
  ASSERT_EQ(by_seed.size(), 16u);
  ASSERT_NE(steps["full360-2d/categorical/5"], steps["full360-2d/categorical/6"]);
  const double cat5 = by_seed["full360-2d/categorical/5"], cat6 = by_seed["full360-2d/categorical/6"];
  const double sirt5 = by_seed["full360-2d/sirt/5"], sirt6 = by_seed["full360-2d/sirt/6"];
  const double margin5 = cat5 - sirt5, margin6 = cat6 - sirt6;
  std::ifstream in(c.out / "results.md");
  const std::string md((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t section = md.find("## fig7 full360-2d");
  ASSERT_NE(section, std::string::npos);
  const std::string table = md.substr(section, md.find("## fig7", section + 1) - section);
  EXPECT_NE(table.find("Mean of 2 phantoms (seeds 5 6)"), std::string::npos) << table;
  const size_t row = table.find("| 48 |");
  ASSERT_NE(row, std::string::npos) << table;
  std::vector<std::string> cells;  // | 48 | categorical (s) | sirt (s) | worst margin (seed S) |
  std::stringstream line(table.substr(row + 1, table.find('\n', row) - row - 1));
  for (std::string cell; std::getline(line, cell, '|');) cells.push_back(cell);
  ASSERT_EQ(cells.size(), 4u) << table;
  // The csv holds 6 digits, the table the unrounded mean.
  EXPECT_NEAR(std::stod(cells[1]), 50 * (cat5 + cat6), 0.006) << table;
  EXPECT_NEAR(std::stod(cells[2]), 50 * (sirt5 + sirt6), 0.006) << table;
  EXPECT_NEAR(std::stod(cells[3]), 100 * std::min(margin5, margin6), 0.006) << table;
  EXPECT_NE(cells[3].find(margin5 <= margin6 ? "(seed 5)" : "(seed 6)"), std::string::npos) << table;

  c.seeds = {5, 5};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "--seeds names seed 5 twice");
}

TEST_F(Bench, BadOptionsAreRefusedBeforeAnythingRuns) {
  BenchCommand c = tiny();
  c.size_2d = 12;  // the phantoms need 16
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "--size must be >= 16");
  c = tiny();
  c.size_3d = 15;
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "--size-3d must be >= 16");
  c = tiny();
  c.methods = {"sirt", "dart", "sirt"};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "--methods names method sirt twice");
  c = tiny();
  c.views_2d = {10, 10};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "--views names");
  c = tiny();
  c.dims = {2, 2};
  EXPECT_THROW(run_bench(c), std::invalid_argument);
  c = tiny();
  c.figures = {"7", "7"};
  EXPECT_THROW(run_bench(c), std::invalid_argument);
  c = tiny();
  c.figures = {"8"};
  EXPECT_THROW(run_bench(c), std::invalid_argument);
  c = tiny();
  c.methods = {"magic"};
  EXPECT_THROW(run_bench(c), std::invalid_argument);
  c = tiny();
  c.dims = {4};
  EXPECT_THROW(run_bench(c), std::invalid_argument);
  c = tiny();
  c.scenarios = {"limited60"};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "unknown --scenarios 'limited60'");
  c.scenarios = {"poisson", "poisson"};
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); },
                                                         "--scenarios names scenario poisson twice");
  // A detector window applies to measured scans; the bench's are simulated.
  c = tiny();
  std::ofstream(dir_ / "crop.json") << R"({"preprocessing": {"crop": [0, 4, 1, 100]}})";
  c.config = dir_ / "crop.json";
  test_support::expect_throw_with<std::invalid_argument>([&] { run_bench(c); }, "applies none of them");
  EXPECT_FALSE(fs::exists(c.out));
}

// The config's projector is the one the bench's scenes and methods use:
// here "cuda", which a CPU build refuses.
TEST_F(Bench, TheConfigsProjectorIsUsed) {
  if (recon::cuda_projector_available()) GTEST_SKIP() << "a CUDA build runs it";
  BenchCommand c = tiny();
  c.figures = {"7"};
  c.methods = {"sirt"};
  c.dims = {2};
  c.scenarios = {"full360"};
  std::ofstream(dir_ / "cuda.json") << R"({"projector": "cuda"})";
  c.config = dir_ / "cuda.json";
  test_support::expect_throw_with<std::runtime_error>([&] { run_bench(c); }, "projector 'cuda'");
}

// --scenarios runs Fig. 7 on the scenarios named, in their order, and no other.
TEST_F(Bench, Figure7RunsOnlyTheScenariosNamed) {
  BenchCommand c = tiny();
  c.figures = {"7"};
  c.methods = {"sirt"};
  c.dims = {2};
  c.scenarios = {"poisson", "limited90"};
  run_bench(c);
  const auto rows = read_csv(c.out / "results.csv");
  ASSERT_EQ(rows.size(), 3u);  // header + 2 scenarios x 1 method
  EXPECT_EQ(rows[1][0], "poisson-2d");
  EXPECT_EQ(rows[2][0], "limited90-2d");
  EXPECT_TRUE(fs::exists(c.out / "fig7_poisson-2d.png"));
  EXPECT_FALSE(fs::exists(c.out / "fig7_full360-2d.png"));
}

// Where the categorical method starts from the tvr-dart row's own run
// (limited angle, the config's TVR-DART settings and iterations), the two
// rows share that run, in either order: their accuracies and iterations
// are those of each method run alone, and the categorical row's time
// includes the start's.
TEST_F(Bench, Figure7SharesTheTvrDartRunWithTheCategoricalStart) {
  std::ofstream(dir_ / "config.json")
      << R"({"categorical": {"iterations": 150, "init": "auto", "init_tvr_dart_iterations": 60},
            "tvr_dart": {"iterations": 60}})";
  auto bench = [&](const std::vector<std::string>& methods, const std::string& name) {
    BenchCommand c = tiny();
    c.out = dir_ / name;
    c.config = dir_ / "config.json";
    c.figures = {"7"};
    c.methods = methods;
    c.dims = {2};
    c.scenarios = {"limited90"};
    c.views_2d = {20};
    run_bench(c);
    std::map<std::string, std::vector<std::string>> by_method;
    for (const auto& row : read_csv(c.out / "results.csv")) by_method[row[1]] = row;
    return by_method;
  };
  const auto alone_categorical = bench({"categorical"}, "categorical");
  const auto alone_tvr_dart = bench({"tvr-dart"}, "tvr-dart");
  for (const auto& order : {std::vector<std::string>{"categorical", "tvr-dart"},
                            std::vector<std::string>{"tvr-dart", "categorical"}}) {
    const auto shared = bench(order, order.front() + "-first");
    for (const auto& [method, alone] :
         {std::pair{"categorical", &alone_categorical}, std::pair{"tvr-dart", &alone_tvr_dart}}) {
      const auto& row = shared.at(method);
      const auto& ref = alone->at(method);
      EXPECT_EQ(row[3], ref[3]) << method << " accuracy, " << order.front() << " first";
      EXPECT_EQ(row[4], ref[4]) << method << " mean IoU";
      EXPECT_EQ(row[6], ref[6]) << method << " iterations";
    }
    EXPECT_GE(std::stod(shared.at("categorical")[5]), std::stod(shared.at("tvr-dart")[5])) << order.front();
  }
}

// results.csv and results.md describe one bench, the latest: a run of
// Fig. 5 alone into the folder of a Fig. 7 run leaves neither file's Fig. 7
// rows, and both are in step after every run.
TEST_F(Bench, ResultsCsvAndMarkdownAreAlwaysTheSameRuns) {
  BenchCommand c = tiny();
  c.figures = {"7"};
  c.methods = {"sirt"};
  c.dims = {2};
  c.scenarios = {"full360"};
  run_bench(c);
  ASSERT_EQ(read_csv(c.out / "results.csv").size(), 2u);
  auto markdown = [&] {
    std::ifstream in(c.out / "results.md");
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  EXPECT_NE(markdown().find("## fig7 full360-2d"), std::string::npos);
  c.figures = {"5"};
  c.command_line = "dxct bench --figure 5";
  run_bench(c);
  EXPECT_EQ(read_csv(c.out / "results.csv").size(), 1u);  // the header
  EXPECT_EQ(markdown().find("## fig7"), std::string::npos) << markdown();
  EXPECT_NE(markdown().find("dxct bench --figure 5"), std::string::npos);
}

// Fig. 11's budget B for a run from TVR-DART is B iterations in all: half
// the TVR-DART start (at most its configured count), the rest categorical
// steps; the other methods and starts get B as their own count.
TEST(IterationBudget, ATvrDartStartTakesHalfOfACategoricalBudget) {
  const ReconConfig base;
  ReconConfig c = with_iteration_budget(base, "categorical", 300, true);
  EXPECT_EQ(c.categorical.init_tvr_dart_iterations, 150);
  EXPECT_EQ(c.categorical.iterations, 150);
  c = with_iteration_budget(base, "categorical", 3001, true);
  EXPECT_EQ(c.categorical.init_tvr_dart_iterations, base.categorical.init_tvr_dart_iterations);
  EXPECT_EQ(c.categorical.iterations, 3001 - base.categorical.init_tvr_dart_iterations);
  c = with_iteration_budget(base, "categorical", 300, false);
  EXPECT_EQ(c.categorical.init_tvr_dart_iterations, base.categorical.init_tvr_dart_iterations);
  EXPECT_EQ(c.categorical.iterations, 300);
  c = with_iteration_budget(base, "tvr-dart", 300, true);
  EXPECT_EQ(c.tvr_dart.iterations, 300);
  EXPECT_EQ(c.categorical.iterations, base.categorical.iterations);
}

// The same through the bench: each categorical row's steps.
TEST_F(Bench, Figure11CountsTheTvrDartStartInTheBudget) {
  BenchCommand c = tiny();
  c.figures = {"11"};
  c.methods = {"categorical"};
  c.dims = {2};
  c.quick = true;
  c.size_2d = 24;
  c.config = dir_ / "tvr_start.json";
  // A prior so strong that no budget converges, and tv_backoffs on: a
  // budget is still every step the run takes, no run again.
  std::ofstream(*c.config)
      << R"({"categorical": {"init": "tvr-dart", "stable_label_steps": 0, "tv_weight": 50, "tv_backoffs": 2}})";
  run_bench(c);
  const auto rows = read_csv(c.out / "results.csv");
  ASSERT_EQ(rows.size(), 1u + 5);
  for (size_t i = 1; i < rows.size(); ++i) {
    const int budget = std::stoi(rows[i][11]);
    EXPECT_EQ(std::stoi(rows[i][6]), budget - std::min(1000, budget / 2)) << "budget " << budget;
  }
}

}  // namespace
}  // namespace dxct::apps
