// The bench's simulated scenes: the weights their data get.
#include "apps/dxct/bench_scenes.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

namespace dxct::apps {
namespace {

BenchScene small(const std::string& scenario, preprocessing::RayWeights weights) {
  BenchScene s;
  s.scenario = scenario;
  s.size = 32;
  s.n_proj = 12;
  s.ray_weights = weights;
  return s;
}

TEST(BenchScenes, PoissonCountsWeightTheRaysAsTheConfigSays) {
  const BuiltScene uniform = build_bench_scene(small("poisson", preprocessing::RayWeights::uniform));
  const BuiltScene weighted = build_bench_scene(small("poisson", preprocessing::RayWeights::transmission));
  // The same noisy depths either way.
  EXPECT_TRUE(at::equal(uniform.problem.tau, weighted.problem.tau));
  const at::Tensor u = uniform.problem.weights, w = weighted.problem.weights, tau = weighted.problem.tau;
  EXPECT_TRUE(at::logical_or(u == 0, u == 1).all().item<bool>());  // valid or not, nothing between
  // Transmission weights: exp(-tau), capped at 1, where the ray is valid.
  const at::Tensor expected = at::where(u > 0, at::exp(-tau.clamp_min(0)), at::zeros_like(tau));
  EXPECT_TRUE(at::allclose(w, expected, 1e-5, 1e-7));
  // Rays through the phantom count less than open ones.
  EXPECT_LT(w.min().item<float>(), 0.5f);
  EXPECT_EQ(w.max().item<float>(), 1.0f);
}

TEST(BenchScenes, NoiseFreeScenesKeepWeightOne) {
  for (const char* scenario : {"full360", "limited90"}) {
    const BuiltScene built = build_bench_scene(small(scenario, preprocessing::RayWeights::transmission));
    EXPECT_TRUE((built.problem.weights == 1).all().item<bool>()) << scenario;
  }
}

}  // namespace
}  // namespace dxct::apps
