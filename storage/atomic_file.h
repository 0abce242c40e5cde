// Atomic file output: write to a temporary file beside the target, flush and
// fsync it, then rename over the target. A reader sees the old file or the
// whole new one, never a half-written one.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

namespace dxct::storage {

// Calls write(tmp_path) to produce the file, then syncs and renames it to
// path. On any failure the temporary file is removed and std::runtime_error
// names the path and the reason (e.g. "No space left on device").
void write_atomic(const std::filesystem::path& path,
                  const std::function<void(const std::filesystem::path&)>& write);

void write_text_atomic(const std::filesystem::path& path,
                       const std::string& text);

// The first half of write_atomic, for files that must be replaced together:
// calls write(tmp) and syncs tmp, a temporary file beside path, and returns
// it for rename_durably(tmp, path). On failure the temporary is removed and
// std::runtime_error names path and the reason.
std::filesystem::path write_temporary(const std::filesystem::path& path,
                                      const std::function<void(const std::filesystem::path&)>& write);

// fsync of a file that is already written (after writing it in place), and
// a rename made durable (the target's folder synced). Both throw
// std::runtime_error naming the path and the reason.
void sync_file(const std::filesystem::path& path);
void rename_durably(const std::filesystem::path& from, const std::filesystem::path& to);
// Removes a file, if there is one, and syncs its folder so the removal
// survives a power cut before later renames do. Throws std::runtime_error
// naming the path and the reason.
void remove_durably(const std::filesystem::path& path);

// Removes the temporaries that writes killed midway (kill -9, power loss)
// left in folder (not its subfolders): files named NAME.tmp-XXXXXX[.ext] as
// write_atomic makes them. Only for a folder no one is writing to. Returns
// how many were removed.
size_t remove_stale_temporaries(const std::filesystem::path& folder);

}  // namespace dxct::storage
