#include "recon/geometry/label_grid.h"

#include <sstream>
#include <stdexcept>

namespace dxct::recon {

VolumeGeometry refined_volume(const VolumeGeometry& volume, int factor) {
  if (factor < 1) {
    throw std::invalid_argument("grid refinement " + std::to_string(factor) + " must be 1 or more");
  }
  VolumeGeometry fine = volume;
  fine.ny *= factor;
  fine.nx *= factor;
  fine.vy_mm /= factor;
  fine.vx_mm /= factor;
  if (!volume.is_2d()) {
    fine.nz *= factor;
    fine.vz_mm /= factor;
  }
  return fine;
}

std::vector<uint8_t> downsample_labels(const std::vector<uint8_t>& labels,
                                       int64_t nz, int64_t ny, int64_t nx,
                                       int factor) {
  if (nz < 1 || ny < 1 || nx < 1) {
    std::ostringstream msg;
    msg << "downsample_labels: shape " << nz << " x " << ny << " x " << nx
        << " must be positive in every axis";
    throw std::invalid_argument(msg.str());
  }
  if (static_cast<int64_t>(labels.size()) != nz * ny * nx) {
    std::ostringstream msg;
    msg << "downsample_labels: " << labels.size() << " labels do not match the "
        << "shape " << nz << " x " << ny << " x " << nx << " (" << nz * ny * nx
        << ")";
    throw std::invalid_argument(msg.str());
  }
  if (factor < 1) {
    std::ostringstream msg;
    msg << "downsample_labels: factor " << factor << " must be 1 or more";
    throw std::invalid_argument(msg.str());
  }
  const int64_t fz = nz == 1 ? 1 : factor;
  if (ny % factor != 0 || nx % factor != 0 || nz % fz != 0) {
    std::ostringstream msg;
    msg << "downsample_labels: shape " << nz << " x " << ny << " x " << nx
        << " is not divisible by factor " << factor
        << " (nz = 1 is left as is)";
    throw std::invalid_argument(msg.str());
  }
  if (factor == 1) return labels;
  const int64_t oz = nz / fz, oy = ny / factor, ox = nx / factor;
  std::vector<uint8_t> out(static_cast<size_t>(oz * oy * ox));
  std::vector<int64_t> counts(256, 0);
  std::vector<uint8_t> seen;
  for (int64_t k = 0; k < oz; ++k) {
    for (int64_t i = 0; i < oy; ++i) {
      for (int64_t j = 0; j < ox; ++j) {
        seen.clear();
        for (int64_t a = 0; a < fz; ++a) {
          for (int64_t b = 0; b < factor; ++b) {
            const uint8_t* row = labels.data() +
                                 ((k * fz + a) * ny + i * factor + b) * nx +
                                 j * factor;
            for (int64_t c = 0; c < factor; ++c) {
              if (counts[row[c]]++ == 0) seen.push_back(row[c]);
            }
          }
        }
        uint8_t best = seen.front();
        for (uint8_t l : seen) {
          if (counts[l] > counts[best] ||
              (counts[l] == counts[best] && l < best)) {
            best = l;
          }
        }
        for (uint8_t l : seen) counts[l] = 0;
        out[static_cast<size_t>((k * oy + i) * ox + j)] = best;
      }
    }
  }
  return out;
}

}  // namespace dxct::recon
