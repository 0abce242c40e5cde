// What the storage stage tells the rest of the live pipeline: a recording
// has started (its header), a frame is on disk, the scan has ended. A
// recording resumed after a restart is told again from the start (header,
// every stored frame, the end if it was recorded), so the stages after
// storage rebuild their state from the disk.
#pragma once

#include <cstdint>
#include <optional>

#include "pipeline/stored_frame.h"
#include "storage/scan_folder.h"

namespace dxct::pipeline {

class StoreListener {
 public:
  virtual ~StoreListener() = default;
  // header.geometry.vectors: the projections stored so far (a resumed
  // recording); nominal_view: a projection's geometry known before any frame
  // (the header's circular geometry at angle 0), empty when every frame
  // brings its own vector.
  virtual void on_recording(const storage::ScanHeader& header,
                            const std::optional<recon::ProjectionVector>& nominal_view) = 0;
  virtual void on_stored(StoredFrame frame) = 0;
  virtual void on_ended(int64_t projections) = 0;
};

}  // namespace dxct::pipeline
