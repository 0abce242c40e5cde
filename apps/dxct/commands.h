// The dxct commands, callable in-process (the CLI in main.cpp parses flags
// into these option structs). Each throws std::exception with a message that
// names the problem and its fix; nothing is written before the inputs have
// been read and checked.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace dxct::apps {

// dxct phantom: a benchmark phantom (label TIFF) and a template scan.json
// (geometry, volume, materials) to simulate it with.
struct PhantomCommand {
  std::filesystem::path out;  // folder: labels.tif, scan.json (template)
  std::string kind = "mixed";
  int64_t size = 128;
  int materials = 5;
  int dims = 2;
  uint64_t seed = 0;
  int supersample = 1;           // phantom finer than the template grid
  double feature_scale = 1.0;    // > 1: coarser features
  std::string geometry = "parallel2d";
  int views = 20;
  std::string angles = "golden";  // golden (over 360) or arc
  double arc_deg = 180.0;
  int64_t detector_cols = 0;      // 0: 1.5 x size
  int64_t detector_rows = 0;      // 3D; 0: 1.5 x size
  double mu_max_per_mm = 0.04;    // materials evenly spaced in [0, mu_max]
  double voxel_mm = 1.0;
};
void run_phantom(const PhantomCommand& command);

// dxct simulate: render a label image/volume through the forward model.
struct SimulateCommand {
  std::filesystem::path like;     // a scan folder or scan.json (template)
  std::filesystem::path phantom;  // uint8 label TIFF
  std::filesystem::path out;      // scan folder to write
  std::optional<double> photons;  // intensity data with Poisson noise
  uint64_t seed = 0;
};
void run_simulate(const SimulateCommand& command);

// dxct reconstruct.
struct ReconstructCommand {
  std::filesystem::path scan;
  std::filesystem::path out;
  std::string method = "categorical";
  std::optional<int> iterations;
  std::optional<std::filesystem::path> config;
  std::optional<std::string> projector;
  std::optional<int> grid_refinement;  // --refine (overrides the config): a factor or kAutoGridRefinement
  bool progress = true;  // a progress bar when stderr is a terminal
};
void run_reconstruct(const ReconstructCommand& command);
// --refine and the config's grid_refinement: "auto" (kAutoGridRefinement,
// recon_config.h) or a factor in [1, kMaxGridRefinement]; throws
// std::invalid_argument naming `where`.
int parse_grid_refinement(const std::string& text, const std::string& where);

// dxct live: serve a scan over TCP (docs/protocol.md), record it into
// DIR/scan/ (a scan folder, every frame synced before it is acknowledged),
// refine the categorical reconstruction in rounds while it arrives
// (DIR/rounds/NNNN/) and, when the scan has ended, write DIR/final/. A
// restart on the same DIR resumes from the stored frames and the solver
// checkpoint (DIR/checkpoint/). --once: exit after the final result is
// written. SIGINT/SIGTERM stop cleanly.
struct LiveCommand {
  std::string listen = "127.0.0.1:5530";  // HOST:PORT (port 0: any free port)
  std::filesystem::path out;
  std::optional<std::filesystem::path> config;
  bool once = false;
  bool progress = true;
  std::optional<double> timeout_s;  // give up when no scan has ended by then
  std::optional<std::filesystem::path> truth;  // label TIFF: score every round
  std::optional<std::string> monitor;          // HOST:PORT of the web monitor
  std::function<void(uint16_t port)> on_monitor_listening;  // for tests
  std::function<void(uint16_t port)> on_listening;  // for tests and scripts
};
void run_live(const LiveCommand& command);

// dxct replay: send a recorded scan folder to a `dxct live` server (dark,
// flat, projections in order) at --fps frames per second or as fast as
// possible; reconnects and resends what was not acknowledged.
struct ReplayCommand {
  std::filesystem::path scan;
  std::string to;  // HOST:PORT
  std::optional<double> fps;
  // Seconds to go on reconnecting, once connected, without a new ACK (a
  // server restarting); acquisition::tcp::TcpSenderOptions::retry_for.
  double retry_for_s = 120;
};
void run_replay(const ReplayCommand& command);

// dxct scanner: a virtual scanner. Renders a label phantom through the
// forward model with the template's geometry (as dxct simulate, with Poisson
// noise when photons are given) and streams it to a `dxct live` server like
// hardware would: dark, flat, then projections at --fps.
struct ScannerCommand {
  std::filesystem::path like;     // template scan folder or scan.json
  std::filesystem::path phantom;  // uint8 label TIFF
  std::string to;                 // HOST:PORT
  std::optional<double> fps;
  std::optional<double> photons;
  uint64_t seed = 0;
  double retry_for_s = 120;  // as ReplayCommand's
};
void run_scanner(const ScannerCommand& command);

// dxct bench: the paper's comparisons on simulated scenes at CPU scale
// (docs/bench.md): Fig. 7 (accuracy against projections for full360,
// limited120, limited90 and poisson, 2D and 3D), Fig. 11 (accuracy against
// time, 120 degrees), Fig. 4j (the formulations), Fig. 5 (simplex strategies
// x optimizers against iteration). Writes DIR/results.csv (scenario, method,
// n_proj, accuracy, mean_iou, seconds, ...), DIR/results.md, PNG plots and
// DIR/convergence.csv. --quick: smaller grids and fewer counts (minutes).
struct BenchCommand {
  std::filesystem::path out;
  bool quick = false;
  std::vector<std::string> figures{"7", "11", "4", "5"};
  std::vector<std::string> methods{"categorical", "sirt", "dart", "tvr-dart"};
  std::vector<int> dims{2, 3};
  // Fig. 7's scenarios (empty: all four; Fig. 11 is the 120 degree case).
  std::vector<std::string> scenarios;
  std::optional<std::filesystem::path> config;
  uint64_t seed = 101;  // phantom seed (the defaults were tuned on others)
  // Fig. 7's phantom seeds (empty: {seed}); the other figures use the first.
  // results.csv has a row per seed, results.md and the plots their mean.
  std::vector<uint64_t> seeds;
  // Overrides of the plan (--quick or full): grid sizes and projection counts.
  std::optional<int64_t> size_2d, size_3d;
  std::vector<int> views_2d, views_3d;
  std::optional<int> fig5_iterations;
  std::string command_line;  // recorded in results.md
};
void run_bench(const BenchCommand& command);

// dxct tune: random search (log-uniform where a parameter spans decades)
// with successive halving (a quarter, half, then the full iteration budget;
// the better half survives each stage) over one method's hyperparameters, on
// limited-angle phantoms with seeds other than the bench's. Writes the best
// config (every section, ready for --config) to --out.
struct TuneCommand {
  std::string method = "categorical";
  std::filesystem::path out;
  std::optional<std::filesystem::path> config;  // the base (default: built in)
  std::optional<std::filesystem::path> log;     // every evaluation, JSON, rewritten after each
  // A --log of an earlier run of the same search (interrupted, say): its
  // evaluations are taken from there instead of being run again.
  std::optional<std::filesystem::path> resume;
  std::vector<std::string> scenarios{"limited120"};  // every scenario with every count and seed
  // 2: parallel-beam slices; 3: cone-beam volumes, as the bench's scenes.
  int dims = 2;
  // Unset: the full bench's for dims (96^2 for 2D, the grid the shipped
  // configs/tuned.json was tuned on; 48^3; 6 or 7 materials; the 3D
  // phantoms' feature scale).
  std::optional<int64_t> size;
  std::optional<int> materials;
  std::optional<double> feature_scale;
  std::vector<int> views{45};  // every count on every seed
  std::vector<uint64_t> seeds{1, 2};
  int candidates = 12;
  uint64_t search_seed = 0;
};
void run_tune(const TuneCommand& command);

// dxct config: the effective reconstruction config (the built-in defaults,
// or --config F with every key filled in) as indented JSON.
std::string effective_config_text(const std::optional<std::filesystem::path>& config);

// "host:port" -> (host, port); throws std::invalid_argument naming the format.
std::pair<std::string, uint16_t> parse_endpoint(const std::string& text, bool allow_port_zero);

}  // namespace dxct::apps
