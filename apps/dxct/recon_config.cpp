#include "apps/dxct/recon_config.h"

#include <fstream>
#include <set>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "recon/projector/projector.h"

namespace dxct::apps {

namespace {

using nlohmann::json;

void check_keys(const json& object, const std::string& where, const std::set<std::string>& allowed) {
  if (!object.is_object()) throw std::invalid_argument(where + " must be a JSON object");
  for (const auto& item : object.items()) {
    if (allowed.count(item.key()) == 0) {
      std::string list;
      for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
      throw std::invalid_argument("unknown config key '" + where + "." + item.key() +
                                  "'; allowed keys: " + list);
    }
  }
}

template <class T>
void read(const json& object, const std::string& where, const char* key, T& out) {
  if (!object.contains(key)) return;
  try {
    out = object.at(key).get<T>();
  } catch (const json::exception&) {
    throw std::invalid_argument("config key '" + where + "." + key + "' has the wrong type");
  }
}

}  // namespace

ReconConfig parse_recon_config(const json& j) {
  ReconConfig c;
  check_keys(j, "config", {"projector", "categorical", "sirt", "dart", "comment"});
  read(j, "config", "projector", c.projector);
  recon::parse_projector_kind(c.projector);
  if (j.contains("categorical")) {
    const json& cj = j.at("categorical");
    check_keys(cj, "categorical",
               {"iterations", "learning_rate", "tv_weight", "tv_epsilon", "surrogate", "gradient", "simplex",
                "optimizer", "momentum", "init", "init_sirt_iterations", "seed"});
    auto& o = c.categorical;
    read(cj, "categorical", "iterations", o.iterations);
    read(cj, "categorical", "learning_rate", o.learning_rate);
    read(cj, "categorical", "tv_weight", o.tv_weight);
    read(cj, "categorical", "tv_epsilon", o.tv_epsilon);
    read(cj, "categorical", "momentum", o.momentum);
    read(cj, "categorical", "init_sirt_iterations", o.init_sirt_iterations);
    read(cj, "categorical", "seed", o.seed);
    std::string s;
    if (cj.contains("surrogate")) { read(cj, "categorical", "surrogate", s); o.surrogate = recon::parse_surrogate(s); }
    if (cj.contains("gradient")) { read(cj, "categorical", "gradient", s); o.gradient = recon::parse_gradient(s); }
    if (cj.contains("simplex")) { read(cj, "categorical", "simplex", s); o.simplex = recon::parse_simplex_method(s); }
    if (cj.contains("optimizer")) { read(cj, "categorical", "optimizer", s); o.optimizer = recon::parse_optimizer(s); }
    if (cj.contains("init")) { read(cj, "categorical", "init", s); o.init = recon::parse_init(s); }
    o.validate();
  }
  if (j.contains("sirt")) {
    check_keys(j.at("sirt"), "sirt", {"iterations"});
    read(j.at("sirt"), "sirt", "iterations", c.sirt.iterations);
    if (c.sirt.iterations < 0) throw std::invalid_argument("sirt.iterations must be >= 0");
  }
  if (j.contains("dart")) {
    const json& dj = j.at("dart");
    check_keys(dj, "dart", {"sirt_start_iterations", "dart_iterations", "sirt_iterations",
                            "free_probability", "smoothing", "seed"});
    auto& d = c.dart;
    read(dj, "dart", "sirt_start_iterations", d.sirt_start_iterations);
    read(dj, "dart", "dart_iterations", d.dart_iterations);
    read(dj, "dart", "sirt_iterations", d.sirt_iterations);
    read(dj, "dart", "free_probability", d.free_probability);
    read(dj, "dart", "smoothing", d.smoothing);
    read(dj, "dart", "seed", d.seed);
    d.validate();
  }
  return c;
}

ReconConfig load_recon_config(const std::filesystem::path& path) {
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

json to_json(const ReconConfig& c) {
  const auto& o = c.categorical;
  return json{{"projector", c.projector},
              {"categorical",
               {{"iterations", o.iterations},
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
                {"seed", o.seed}}},
              {"sirt", {{"iterations", c.sirt.iterations}}},
              {"dart",
               {{"sirt_start_iterations", c.dart.sirt_start_iterations},
                {"dart_iterations", c.dart.dart_iterations},
                {"sirt_iterations", c.dart.sirt_iterations},
                {"free_probability", c.dart.free_probability},
                {"smoothing", c.dart.smoothing},
                {"seed", c.dart.seed}}}};
}

}  // namespace dxct::apps
