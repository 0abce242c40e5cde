// The projector pair of a scan: forward A (volume -> optical depths), back
// projection A^T (its exact adjoint) and the squared-length back projection
// c = (A o A)^T w, with A_ri the exact intersection length (mm) of ray r with
// voxel i (recon/projector/ray_tracing.h).
//
// Tensors: volumes have voxel_count() elements (any shape, e.g. [nz, ny, nx]),
// sinograms ray_count() elements ([n_proj, rows, cols]); float32 or float64,
// on the CPU (any projector) or on the CUDA device (cuda-ray). Outputs have
// the input's dtype and device.
// Tests: tests/recon/test_projector.cpp.
#pragma once

#include <memory>
#include <string>

#include <ATen/Tensor.h>

#include "recon/geometry/geometry.h"

namespace dxct::recon {

class Projector {
 public:
  Projector(ProjectionGeometry geometry, VolumeGeometry volume);
  virtual ~Projector() = default;
  Projector(const Projector&) = delete;
  Projector& operator=(const Projector&) = delete;

  // A x: returns [n_proj, rows, cols].
  virtual at::Tensor forward(const at::Tensor& volume) const = 0;
  // A^T y: returns [nz, ny, nx].
  virtual at::Tensor back(const at::Tensor& sinogram) const = 0;
  // (A o A)^T w: returns [nz, ny, nx].
  virtual at::Tensor back_squared(const at::Tensor& weights) const = 0;
  virtual std::string name() const = 0;

  const ProjectionGeometry& geometry() const { return geometry_; }
  const VolumeGeometry& volume() const { return volume_; }

 protected:
  // Checks dtype, element count and device (a CPU projector refuses a CUDA
  // tensor); returns a contiguous tensor.
  at::Tensor check_volume(const at::Tensor& volume) const;
  at::Tensor check_sinogram(const at::Tensor& sinogram) const;
  virtual bool on_cuda() const { return false; }

 private:
  ProjectionGeometry geometry_;
  VolumeGeometry volume_;
};

enum class ProjectorKind {
  automatic,  // the cached matrix when it fits the budget, else ray (CPU)
  ray,        // matrix-free DDA on the CPU (any geometry)
  matrix,     // cached sparse system matrix on the CPU (best for 2D)
  cuda,       // matrix-free DDA on a CUDA device
};

ProjectorKind parse_projector_kind(const std::string& name);

struct ProjectorOptions {
  ProjectorKind kind = ProjectorKind::automatic;
  double matrix_budget_bytes = 2.0e9;         // automatic picks matrix below
};

std::unique_ptr<Projector> make_projector(const ProjectionGeometry& geometry,
                                          const VolumeGeometry& volume,
                                          const ProjectorOptions& options = {});

bool cuda_projector_available();


}  // namespace dxct::recon
