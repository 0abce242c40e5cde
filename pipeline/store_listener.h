// What the storage stage tells the rest of the live pipeline: a recording
// has started (its header), a frame is on disk, the scan has ended. A
// recording resumed after a restart is told again from the start (header,
// every stored frame, the end if it was recorded), so the stages after
// storage rebuild their state from the disk.
#pragma once

#include <cstdint>

#include "pipeline/stored_frame.h"
#include "storage/scan_folder.h"

namespace dxct::pipeline {

class StoreListener {
 public:
  virtual ~StoreListener() = default;
  virtual void on_recording(const storage::ScanHeader& header) = 0;
  virtual void on_stored(StoredFrame frame) = 0;
  virtual void on_ended(int64_t projections) = 0;
};

}  // namespace dxct::pipeline
