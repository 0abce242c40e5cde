#include "recon/projector/projector.h"

#include <stdexcept>

#include <ATen/ATen.h>

#include "recon/projector/cpu_matrix_projector.h"
#include "recon/projector/cpu_ray_projector.h"
#if DXCT_WITH_CUDA
#include "recon/projector/cuda/cuda_ray_projector.h"
#endif

namespace dxct::recon {

Projector::Projector(ProjectionGeometry geometry, VolumeGeometry volume)
    : geometry_(std::move(geometry)), volume_(volume) {
  geometry_.validate();
  volume_.validate();
  if (is_2d(geometry_.type) != volume_.is_2d()) {
    throw std::invalid_argument(
        "geometry " + to_string(geometry_.type) + " does not fit a " +
        (volume_.is_2d() ? "2D" : "3D") +
        " volume; use a 2D geometry with shape [ny, nx] or a 3D one with "
        "[nz, ny, nx]");
  }
}

namespace {
// cuda: the projector runs on a CUDA device, and takes CPU tensors too.
at::Tensor check_tensor(const at::Tensor& t, int64_t expected,
                        const char* what, bool cuda) {
  if (!t.defined()) throw std::invalid_argument(std::string(what) + " is undefined");
  if (t.scalar_type() != at::kFloat && t.scalar_type() != at::kDouble) {
    throw std::invalid_argument(std::string(what) +
                                " must be float32 or float64");
  }
  if (t.numel() != expected) {
    throw std::invalid_argument(std::string(what) + " has " +
                                std::to_string(t.numel()) + " elements, expected " +
                                std::to_string(expected));
  }
  if (t.is_cuda() && !cuda) {
    throw std::invalid_argument(std::string(what) + " is on a CUDA device but this projector runs on the CPU; "
                                "pass a CPU tensor");
  }
  return t.contiguous();
}
}  // namespace

at::Tensor Projector::check_volume(const at::Tensor& volume) const {
  return check_tensor(volume, volume_.voxel_count(), "volume", on_cuda());
}

at::Tensor Projector::check_sinogram(const at::Tensor& sinogram) const {
  return check_tensor(sinogram, geometry_.ray_count(), "sinogram", on_cuda());
}

ProjectorKind parse_projector_kind(const std::string& name) {
  if (name == "auto" || name == "automatic") return ProjectorKind::automatic;
  if (name == "ray") return ProjectorKind::ray;
  if (name == "matrix") return ProjectorKind::matrix;
  if (name == "cuda") return ProjectorKind::cuda;
  throw std::invalid_argument("unknown projector '" + name +
                              "'; use one of: auto, ray, matrix, cuda");
}

bool cuda_projector_available() {
#if DXCT_WITH_CUDA
  return at::hasCUDA();
#else
  return false;
#endif
}

std::unique_ptr<Projector> make_projector(const ProjectionGeometry& geometry,
                                          const VolumeGeometry& volume,
                                          const ProjectorOptions& options) {
  ProjectorKind kind = options.kind;
  // The solvers run on the CPU, so automatic picks a CPU projector; the
  // CUDA one is asked for by name.
  if (kind == ProjectorKind::automatic) {
    const double bytes = 16.0 * CpuMatrixProjector::estimate_nonzeros(geometry, volume);
    kind = bytes <= options.matrix_budget_bytes ? ProjectorKind::matrix : ProjectorKind::ray;
  }
  switch (kind) {
    case ProjectorKind::ray:
      return std::make_unique<CpuRayProjector>(geometry, volume);
    case ProjectorKind::matrix:
      return std::make_unique<CpuMatrixProjector>(geometry, volume);
    case ProjectorKind::cuda:
      if (geometry.subrays > 1) {
        throw std::invalid_argument("projector 'cuda' traces one ray per pixel, and this geometry has " +
                                    std::to_string(geometry.subrays) +
                                    " sub-rays per pixel side; use --projector auto (a CPU projector)");
      }
#if DXCT_WITH_CUDA
      if (!cuda_projector_available()) {
        throw std::runtime_error("projector 'cuda' asked for, but no CUDA "
                                 "device is visible; use --projector auto");
      }
      return std::make_unique<CudaRayProjector>(geometry, volume);
#else
      throw std::runtime_error(
          "projector 'cuda' asked for, but this build has no CUDA support "
          "(it needs a CUDA build of libtorch); use --projector auto");
#endif
    case ProjectorKind::automatic:
      break;
  }
  throw std::logic_error("unhandled projector kind");
}

}  // namespace dxct::recon
