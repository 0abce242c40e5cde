// The masked projector: adjoint identity, zero outside the support, and
// refusals.
#include "recon/projector/masked_projector.h"

#include <stdexcept>

#include <ATen/ATen.h>
#include <gtest/gtest.h>

namespace dxct::recon {
namespace {

std::unique_ptr<Projector> small_fan(int64_t n) {
  CircularGeometry c;
  c.type = GeometryType::fan2d;
  c.cols = 24;
  c.source_origin_mm = 60;
  c.origin_detector_mm = 30;
  for (int k = 0; k < 9; ++k) c.angles_rad.push_back(0.37 * k);
  VolumeGeometry v;
  v.ny = v.nx = n;
  return make_projector(expand(c), v);
}

TEST(MaskedProjector, AdjointAndSupport) {
  const int64_t n = 12;
  at::Tensor mask = at::zeros({1, n, n}, at::kFloat);
  mask.index_put_({0, at::indexing::Slice(2, 9), at::indexing::Slice(3, 10)}, 1.0f);
  MaskedProjector p(small_fan(n), mask);
  at::manual_seed(3);
  const at::Tensor x = at::rand({1, n, n}, at::kDouble);
  const at::Tensor y = at::rand({9, 1, 24}, at::kDouble);
  const double lhs = (p.forward(x) * y).sum().item<double>();
  const double rhs = (x * p.back(y)).sum().item<double>();
  EXPECT_NEAR(lhs, rhs, 1e-9 * std::abs(lhs));
  // Only the masked voxels count, and nothing comes back outside them.
  const auto inner = small_fan(n);
  EXPECT_TRUE(at::allclose(p.forward(x), inner->forward(x * mask.to(at::kDouble))));
  EXPECT_EQ((p.back(y) * (1 - mask.to(at::kDouble))).abs().sum().item<double>(), 0.0);
  const at::Tensor w = at::ones({9 * 24}, at::kFloat);
  EXPECT_EQ((p.back_squared(w) * (1 - mask)).abs().sum().item<float>(), 0.0f);
  EXPECT_NE(p.name().find("+support"), std::string::npos);
}

TEST(MaskedProjector, Refusals) {
  EXPECT_THROW(MaskedProjector(nullptr, at::ones({4})), std::invalid_argument);
  EXPECT_THROW(MaskedProjector(small_fan(8), at::ones({7})), std::invalid_argument);
  EXPECT_THROW(MaskedProjector(small_fan(8), at::full({64}, 0.5)), std::invalid_argument);
}

}  // namespace
}  // namespace dxct::recon
