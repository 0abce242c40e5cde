#include "apps/dxct/recon_config.h"

#include "apps/dxct/commands.h"

#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <set>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include <nlohmann/json.hpp>

#include "recon/projector/projector.h"

namespace dxct::apps {

namespace {

using nlohmann::json;

template <class T>
struct is_integer_list : std::false_type {};
template <class V>
struct is_integer_list<std::vector<V>> : std::bool_constant<std::is_integral_v<V> && !std::is_same_v<V, bool>> {};

// One JSON object of the config: every key read is named once, and finish()
// refuses the keys nobody read, listing the allowed ones.
class Section {
 public:
  Section(const json& object, std::string where) : object_(object), where_(std::move(where)) {
    if (!object_.is_object()) throw std::invalid_argument(where_ + " must be a JSON object");
  }

  template <class T>
  Section& field(const char* key, T& out) {
    allowed_.insert(key);
    if (!object_.contains(key)) return *this;
    const std::string name = "config key '" + where_ + "." + key + "'";
    if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
      out = integer<T>(object_.at(key), name);
      return *this;
    } else if constexpr (is_integer_list<T>::value) {
      const json& list = object_.at(key);
      if (!list.is_array()) throw std::invalid_argument(name + " must be a list of whole numbers");
      T values;
      for (const json& v : list) values.push_back(integer<typename T::value_type>(v, name));
      out = std::move(values);
      return *this;
    }
    try {
      out = object_.at(key).get<T>();
    } catch (const json::exception&) {
      throw std::invalid_argument("config key '" + where_ + "." + key + "' has the wrong type");
    }
    return *this;
  }

  // A string naming one of an enum's values, parsed by parse (whose error,
  // listing the allowed names, is prefixed with the key).
  template <class E>
  Section& choice(const char* key, E& out, E (*parse)(const std::string&)) {
    std::string name;
    field(key, name);
    if (!object_.contains(key)) return *this;
    try {
      out = parse(name);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument("config key '" + where_ + "." + key + "': " + e.what());
    }
    return *this;
  }

  template <class Read>
  Section& section(const char* key, Read&& read) {
    allowed_.insert(key);
    if (object_.contains(key)) {
      Section inner(object_.at(key), where_ == "config" ? std::string(key) : where_ + "." + key);
      read(inner);
      inner.finish();
    }
    return *this;
  }

  Section& ignore(const char* key) {
    allowed_.insert(key);
    return *this;
  }

  // A whole number that fits T: nlohmann's get<int> would take 2.7 as 2,
  // true as 1 and 2^32 as 0. A whole value written as a float (3e3) is one.
  template <class T>
  static T integer(const json& value, const std::string& name) {
    constexpr T lo = std::numeric_limits<T>::min(), hi = std::numeric_limits<T>::max();
    const std::string range = "[" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
    if (value.is_number_float()) {
      const double d = value.get<double>();
      if (!(std::isfinite(d) && d == std::floor(d))) {
        throw std::invalid_argument(name + " must be a whole number, found " + value.dump());
      }
      // hi + 1 is a power of two, exact in a double.
      if (d < static_cast<double>(lo) || d >= static_cast<double>(hi) + 1.0) {
        throw std::invalid_argument(name + " is " + value.dump() + ", outside " + range);
      }
      return static_cast<T>(d);
    }
    if (!value.is_number_integer()) {
      throw std::invalid_argument(name + " must be a whole number, found " + value.dump());
    }
    // Parsed text keeps a non-negative number as uint64_t; JSON built in code
    // (json{{"iterations", 7}}) holds int64_t of either sign.
    if (value.is_number_unsigned()) {
      const uint64_t u = value.get<uint64_t>();
      if (u > static_cast<uint64_t>(hi)) throw std::invalid_argument(name + " is " + value.dump() + ", outside " + range);
      return static_cast<T>(u);
    }
    const int64_t i = value.get<int64_t>();
    if (i < static_cast<int64_t>(lo) || (i > 0 && static_cast<uint64_t>(i) > static_cast<uint64_t>(hi))) throw std::invalid_argument(name + " is " + value.dump() + ", outside " + range);
    return static_cast<T>(i);
  }

  void finish() const {
    for (const auto& item : object_.items()) {
      if (allowed_.count(item.key()) != 0) continue;
      std::string list;
      for (const auto& a : allowed_) list += (list.empty() ? "" : ", ") + a;
      throw std::invalid_argument("unknown config key '" + where_ + "." + item.key() +
                                  "'; allowed keys: " + list);
    }
  }

 private:
  const json& object_;
  std::string where_;
  std::set<std::string> allowed_;
};

// A key that holds a count in [1, max] or a keyword standing for keyword_value
// (preprocessing.bin: "auto"; preprocessing.subrays: "bin").
struct CountOrKeyword {
  const char* key;
  const char* noun;  // what the count is, for the error message
  const char* keyword;
  int keyword_value;
  int max;
  const char* meaning;  // of the keyword, for the error message

  json to_json(int value) const { return value == keyword_value ? json(keyword) : json(value); }
  int parse(const json& value) const {
    if (value.is_string() && value.get<std::string>() == keyword) return keyword_value;
    if (value.is_number_integer() && value.get<int64_t>() >= 1 && value.get<int64_t>() <= max) return value.get<int>();
    throw std::invalid_argument(std::string(key) + " must be a " + noun + " in [1, " + std::to_string(max) + "] or \"" +
                                keyword + "\" (" + meaning + "), got " + value.dump());
  }
};

const CountOrKeyword kGridRefinement{"grid_refinement", "factor", "auto", kAutoGridRefinement, kMaxGridRefinement,
                                     "the categorical method refined 2x when that fits the data far better"};
const CountOrKeyword kBin{"preprocessing.bin", "factor", "auto", preprocessing::kAutoBin, 64, "as wide as a voxel"};
const CountOrKeyword kSubrays{"preprocessing.subrays", "count", "bin", preprocessing::kSubraysPerBin, recon::kMaxSubrays,
                              "as many as the bin factor"};

// The keys of the design-space baselines' sections.
template <class Options>
auto iterations_and_tv(Options& o) {
  return [&o](Section& s) { s.field("iterations", o.iterations).field("tv_weight", o.tv_weight); };
}

template <class Options>
json iterations_and_tv_json(const Options& o) {
  return {{"iterations", o.iterations}, {"tv_weight", o.tv_weight}};
}

}  // namespace

void check_grid_refinement(int factor) {
  kGridRefinement.parse(factor == kAutoGridRefinement ? json("auto") : json(factor));
}

int parse_grid_refinement(const std::string& text, const std::string& where) {
  const bool digits = !text.empty() && text.size() < 4 && text.find_first_not_of("0123456789") == std::string::npos;
  CountOrKeyword flag = kGridRefinement;
  flag.key = where.c_str();
  return flag.parse(digits ? json(std::stoi(text)) : json(text));
}

void check_refinement(const ReconConfig& config) {
  recon::GridRefinementOptions options = config.refinement;
  options.automatic = config.grid_refinement == kAutoGridRefinement;
  options.validate();
}

void require_scan_grid(const ReconConfig& config, const std::string& command) {
  if (config.grid_refinement != 1 && config.grid_refinement != kAutoGridRefinement) {
    throw std::invalid_argument("grid_refinement " + kGridRefinement.to_json(config.grid_refinement).dump() +
                                ": dxct " + command + " runs on the scan's grid (dxct live's final round: "
                                "\"auto\" as dxct reconstruct); set grid_refinement to 1 or \"auto\" (a "
                                "factor: dxct reconstruct --refine N)");
  }
}

void require_no_detector_window(const ReconConfig& config, const std::string& why) {
  const preprocessing::DetectorWindow& w = config.window;
  const preprocessing::DetectorWindow standard = preprocessing::auto_binned_window();
  if (w.row0 != 0 || w.col0 != 0 || w.rows != 0 || w.cols != 0 || w.bin != standard.bin ||
      w.subrays != standard.subrays) {
    throw std::invalid_argument("preprocessing crop / bin / subrays: " + why +
                                " and applies none of them; remove them from the config (or set crop [0, 0, 0, "
                                "0], bin \"auto\", subrays \"bin\")");
  }
}

ReconConfig parse_recon_config(const json& j) {
  ReconConfig c;
  json grid_refinement = kGridRefinement.to_json(c.grid_refinement);
  Section(j, "config")
      .ignore("comment")
      .field("projector", c.projector)
      .field("grid_refinement", grid_refinement)
      .section("categorical",
               [&](Section& s) {
                 auto& o = c.categorical;
                 s.field("iterations", o.iterations)
                     .field("stable_label_steps", o.stable_label_steps)
                     .field("keep_better_start", o.keep_better_start)
                     .field("tv_backoffs", o.tv_backoffs)
                     .field("tv_backoff_factor", o.tv_backoff_factor)
                     .field("learning_rate", o.learning_rate)
                     .field("tv_weight", o.tv_weight)
                     .field("tv_epsilon", o.tv_epsilon)
                     .field("momentum", o.momentum)
                     .field("init_sirt_iterations", o.init_sirt_iterations)
                     .field("init_tvr_dart_iterations", o.init_tvr_dart_iterations)
                     .field("init_tvr_dart_tv_factor", o.init_tvr_dart_tv_factor)
                     .field("init_tvr_dart_tv_factor_3d", o.init_tvr_dart_tv_factor_3d)
                     .field("tv_reference_rays_per_voxel", o.tv_reference_rays_per_voxel)
                     .field("seed", o.seed)
                     .choice("surrogate", o.surrogate, recon::parse_surrogate)
                     .choice("gradient", o.gradient, recon::parse_gradient)
                     .choice("simplex", o.simplex, recon::parse_simplex_method)
                     .choice("optimizer", o.optimizer, recon::parse_optimizer)
                     .choice("init", o.init, recon::parse_init)
                     .choice("normalization", o.normalization, recon::parse_normalization)
                     .section("offsets", [&](Section& f) {
                       f.field("enabled", o.offsets.enabled)
                           .field("weight", o.offsets.weight)
                           .field("sigma_per_mm", o.offsets.sigma_per_mm)
                           .field("sigma_fraction", o.offsets.sigma_fraction)
                           .field("learning_rate", o.offsets.learning_rate);
                     });
               })
      .section("refinement",
               [&](Section& s) {
                 s.field("iterations", c.refinement.iterations)
                     .field("tv_factor", c.refinement.tv_factor)
                     .field("start", c.refinement.start)
                     .field("probe_iterations", c.refinement.probe_iterations)
                     .field("probe_ratio", c.refinement.probe_ratio)
                     .field("check_iterations", c.refinement.check_iterations)
                     .field("min_decline", c.refinement.min_decline)
                     .field("keep_ratio", c.refinement.keep_ratio);
               })
      .section("sirt", [&](Section& s) { s.field("iterations", c.sirt.iterations); })
      .section("dart",
               [&](Section& s) {
                 auto& d = c.dart;
                 s.field("sirt_start_iterations", d.sirt_start_iterations)
                     .field("dart_iterations", d.dart_iterations)
                     .field("sirt_iterations", d.sirt_iterations)
                     .field("free_probability", d.free_probability)
                     .field("smoothing", d.smoothing)
                     .field("seed", d.seed);
               })
      .section("tvr_dart",
               [&](Section& s) {
                 auto& t = c.tvr_dart;
                 s.field("sharpness", t.sharpness)
                     .field("tv_weight", t.tv_weight)
                     .field("huber_epsilon", t.huber_epsilon)
                     .field("iterations", t.iterations)
                     .field("sirt_start_iterations", t.sirt_start_iterations)
                     .field("estimate_gray_levels", t.estimate_gray_levels)
                     .field("evaluations_per_iteration", t.evaluations_per_iteration);
               })
      .section("continuous_rounding", iterations_and_tv(c.continuous_rounding))
      .section("entropy_relaxation", iterations_and_tv(c.entropy_relaxation))
      .section("gumbel_softmax", iterations_and_tv(c.gumbel_softmax))
      .section("multilabeling", iterations_and_tv(c.multilabeling))
      .section("live",
               [&](Section& s) {
                 s.field("round_iterations", c.live.round_iterations)
                     .field("final_iterations", c.live.final_iterations)
                     .field("round_seconds", c.live.round_seconds)
                     .field("final_offline_run", c.live.final_offline_run);
               })
      .section("preprocessing",
               [&](Section& s) {
                 std::vector<int64_t> crop{0, 0, 0, 0};
                 json bin = kBin.to_json(c.window.bin);
                 json subrays = kSubrays.to_json(c.window.subrays);
                 s.field("crop", crop)
                     .field("bin", bin)
                     .field("subrays", subrays)
                     .choice("weights", c.ray_weights, preprocessing::parse_ray_weights);
                 c.window.bin = kBin.parse(bin);
                 c.window.subrays = kSubrays.parse(subrays);
                 if (crop.size() != 4) {
                   throw std::invalid_argument("preprocessing.crop must be [row0, col0, rows, cols]");
                 }
                 c.window.row0 = crop[0];
                 c.window.col0 = crop[1];
                 c.window.rows = crop[2];
                 c.window.cols = crop[3];
               })
      .finish();
  recon::parse_projector_kind(c.projector);
  c.grid_refinement = kGridRefinement.parse(grid_refinement);
  // "auto" with a fresh start is refused once --refine is applied
  // (check_refinement in dxct reconstruct), since a factor there may replace
  // either "auto" of a file.
  c.refinement.validate();
  c.categorical.validate();
  if (c.sirt.iterations < 0) throw std::invalid_argument("sirt.iterations must be >= 0");
  c.dart.validate();
  c.tvr_dart.validate();
  c.continuous_rounding.validate();
  c.entropy_relaxation.validate();
  c.gumbel_softmax.validate();
  c.multilabeling.validate();
  if (c.live.round_iterations < 1) throw std::invalid_argument("live.round_iterations must be >= 1");
  if (c.live.final_iterations < 0) throw std::invalid_argument("live.final_iterations must be >= 0");
  if (!(c.live.round_seconds >= 0)) {
    throw std::invalid_argument("live.round_seconds must be >= 0 (0: rounds are never cut short)");
  }
  return c;
}

ReconConfig load_recon_config(const std::filesystem::path& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    throw std::invalid_argument("config file '" + path.string() +
                                "' is a folder; give --config a JSON file such as configs/default.json");
  }
  std::ifstream in(path);
  if (!in) {
    throw std::invalid_argument("cannot open config file '" + path.string() +
                                "'; check the path given to --config");
  }
  json j;
  try {
    in >> j;
  } catch (const json::exception& e) {
    throw std::invalid_argument("config file '" + path.string() + "' is not valid JSON: " + e.what());
  }
  try {
    return parse_recon_config(j);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("config file '" + path.string() + "': " + e.what());
  }
}

recon::CategoricalOptions categorical_options(const ReconConfig& config) {
  recon::CategoricalOptions o = config.categorical;
  o.init_tvr_dart = config.tvr_dart;
  return o;
}

json to_json(const ReconConfig& c) {
  const auto& o = c.categorical;
  return json{{"projector", c.projector},
              {"grid_refinement", kGridRefinement.to_json(c.grid_refinement)},
              {"categorical",
               {{"iterations", o.iterations},
                {"stable_label_steps", o.stable_label_steps},
                {"keep_better_start", o.keep_better_start},
                {"tv_backoffs", o.tv_backoffs},
                {"tv_backoff_factor", o.tv_backoff_factor},
                {"learning_rate", o.learning_rate},
                {"tv_weight", o.tv_weight},
                {"tv_epsilon", o.tv_epsilon},
                {"surrogate", recon::to_string(o.surrogate)},
                {"gradient", recon::to_string(o.gradient)},
                {"simplex", recon::to_string(o.simplex)},
                {"optimizer", recon::to_string(o.optimizer)},
                {"momentum", o.momentum},
                {"init", recon::to_string(o.init)},
                {"init_sirt_iterations", o.init_sirt_iterations},
                {"init_tvr_dart_iterations", o.init_tvr_dart_iterations},
                {"init_tvr_dart_tv_factor", o.init_tvr_dart_tv_factor},
                {"init_tvr_dart_tv_factor_3d", o.init_tvr_dart_tv_factor_3d},
                {"tv_reference_rays_per_voxel", o.tv_reference_rays_per_voxel},
                {"normalization", recon::to_string(o.normalization)},
                {"seed", o.seed},
                {"offsets",
                 {{"enabled", o.offsets.enabled},
                  {"weight", o.offsets.weight},
                  {"sigma_per_mm", o.offsets.sigma_per_mm},
                  {"sigma_fraction", o.offsets.sigma_fraction},
                  {"learning_rate", o.offsets.learning_rate}}}}},
              {"refinement",
               {{"iterations", c.refinement.iterations},
                {"tv_factor", c.refinement.tv_factor},
                {"start", c.refinement.start},
                {"probe_iterations", c.refinement.probe_iterations},
                {"probe_ratio", c.refinement.probe_ratio},
                {"check_iterations", c.refinement.check_iterations},
                {"min_decline", c.refinement.min_decline},
                {"keep_ratio", c.refinement.keep_ratio}}},
              {"sirt", {{"iterations", c.sirt.iterations}}},
              {"dart",
               {{"sirt_start_iterations", c.dart.sirt_start_iterations},
                {"dart_iterations", c.dart.dart_iterations},
                {"sirt_iterations", c.dart.sirt_iterations},
                {"free_probability", c.dart.free_probability},
                {"smoothing", c.dart.smoothing},
                {"seed", c.dart.seed}}},
              {"tvr_dart",
               {{"sharpness", c.tvr_dart.sharpness},
                {"tv_weight", c.tvr_dart.tv_weight},
                {"huber_epsilon", c.tvr_dart.huber_epsilon},
                {"iterations", c.tvr_dart.iterations},
                {"sirt_start_iterations", c.tvr_dart.sirt_start_iterations},
                {"estimate_gray_levels", c.tvr_dart.estimate_gray_levels},
                {"evaluations_per_iteration", c.tvr_dart.evaluations_per_iteration}}},
              {"continuous_rounding", iterations_and_tv_json(c.continuous_rounding)},
              {"entropy_relaxation", iterations_and_tv_json(c.entropy_relaxation)},
              {"gumbel_softmax", iterations_and_tv_json(c.gumbel_softmax)},
              {"multilabeling", iterations_and_tv_json(c.multilabeling)},
              {"live",
               {{"round_iterations", c.live.round_iterations},
                {"final_iterations", c.live.final_iterations},
                {"round_seconds", c.live.round_seconds},
                {"final_offline_run", c.live.final_offline_run}}},
              {"preprocessing",
               {{"crop", {c.window.row0, c.window.col0, c.window.rows, c.window.cols}},
                {"bin", kBin.to_json(c.window.bin)},
                {"subrays", kSubrays.to_json(c.window.subrays)},
                {"weights", preprocessing::to_string(c.ray_weights)}}}};
}

std::string effective_config_text(const std::optional<std::filesystem::path>& config) {
  return to_json(config ? load_recon_config(*config) : ReconConfig{}).dump(2) + "\n";
}

}  // namespace dxct::apps
