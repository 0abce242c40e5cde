#include "storage/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdint>
#include <random>
#include <stdexcept>
#include <system_error>

namespace dxct::storage {

namespace fs = std::filesystem;

namespace {

// strerror text ("No space left on device"), thread-safe.
std::string errno_text(int err) {
  return std::generic_category().message(err);
}

[[noreturn]] void fail(const fs::path& path, const std::string& reason) {
  throw std::runtime_error("cannot write '" + path.string() + "': " + reason);
}

// Whether name is NAME.tmp-XXXXXX + NAME's extension (create_temporary).
bool is_temporary_name(const std::string& name) {
  const size_t at = name.rfind(".tmp-");
  if (at == std::string::npos || at == 0) return false;
  const std::string target = name.substr(0, at);
  const std::string ext = fs::path(target).extension().string();
  const std::string rest = name.substr(at + 5);
  if (rest.size() != 6 + ext.size() || rest.compare(6, std::string::npos, ext) != 0) return false;
  return std::all_of(rest.begin(), rest.begin() + 6,
                     [](char c) { return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9'); });
}

// Creates an empty, uniquely named file beside path whose name keeps path's
// extension (OpenCV picks the image format from it):
//   DIR/name.ext  ->  DIR/name.ext.tmp-XXXXXX.ext
// Mode 0666 filtered by the umask, as for any new file (mkstemp would give
// 0600 and the renamed target would be unreadable to others).
fs::path create_temporary(const fs::path& path) {
  static const char kAlphabet[] = "abcdefghijklmnopqrstuvwxyz0123456789";
  static std::atomic<unsigned> counter{0};
  const fs::path dir = path.has_parent_path() ? path.parent_path() : ".";
  const std::string ext = path.extension().string();
  std::random_device device;
  std::mt19937_64 random(
      (static_cast<uint64_t>(device()) << 32) ^ device() ^
      (static_cast<uint64_t>(::getpid()) << 16) ^ counter.fetch_add(1));
  int err = 0;
  for (int attempt = 0; attempt < 100; ++attempt) {
    std::string suffix(6, 'x');
    for (char& c : suffix) c = kAlphabet[random() % (sizeof(kAlphabet) - 1)];
    const fs::path tmp =
        dir / (path.filename().string() + ".tmp-" + suffix + ext);
    const int fd =
        ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0) {
      ::close(fd);
      return tmp;
    }
    err = errno;
    if (err != EEXIST) break;
  }
  fail(path, "cannot create a temporary file in '" + dir.string() +
                 "': " + errno_text(err) +
                 "; check that the folder exists and is writable");
}

void fsync_path(const fs::path& path, int flags, const fs::path& target) {
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) {
    const int err = errno;
    fail(target, "cannot open '" + path.string() + "' to sync it: " +
                     errno_text(err));
  }
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    fail(target, "fsync of '" + path.string() + "' failed: " +
                     errno_text(err));
  }
  if (::close(fd) != 0) {
    const int err = errno;
    fail(target, "closing '" + path.string() + "' failed: " +
                     errno_text(err));
  }
}

void remove_quietly(const fs::path& path) {
  std::error_code ignored;
  fs::remove(path, ignored);
}

}  // namespace

fs::path write_temporary(const fs::path& path,
                         const std::function<void(const fs::path&)>& write) {
  if (path.empty() || !path.has_filename()) {
    throw std::runtime_error("cannot write '" + path.string() +
                             "': not a file name; give a path to a file");
  }
  const fs::path tmp = create_temporary(path);
  try {
    try {
      write(tmp);
    } catch (const std::exception& e) {
      fail(path, e.what());
    }
    fsync_path(tmp, O_RDONLY, path);
  } catch (...) {
    remove_quietly(tmp);
    throw;
  }
  return tmp;
}

void write_atomic(const fs::path& path,
                  const std::function<void(const fs::path&)>& write) {
  const fs::path tmp = write_temporary(path, write);
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    remove_quietly(tmp);
    fail(path, "rename from '" + tmp.string() + "' failed: " +
                   errno_text(err));
  }
  // The rename is done; syncing the folder makes it survive a power cut.
  const fs::path dir = path.has_parent_path() ? path.parent_path() : ".";
  fsync_path(dir, O_RDONLY | O_DIRECTORY, path);
}

void write_text_atomic(const fs::path& path, const std::string& text) {
  write_atomic(path, [&text](const fs::path& tmp) {
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_TRUNC | O_CLOEXEC);
    if (fd < 0) {
      const int err = errno;
      throw std::runtime_error("cannot open '" + tmp.string() +
                               "': " + errno_text(err));
    }
    const char* data = text.data();
    size_t left = text.size();
    while (left > 0) {
      const ssize_t n = ::write(fd, data, left);
      if (n < 0) {
        if (errno == EINTR) continue;
        const int err = errno;
        ::close(fd);
        throw std::runtime_error("write to '" + tmp.string() +
                                 "' failed: " + errno_text(err));
      }
      data += n;
      left -= static_cast<size_t>(n);
    }
    if (::close(fd) != 0) {
      const int err = errno;
      throw std::runtime_error("closing '" + tmp.string() +
                               "' failed: " + errno_text(err));
    }
  });
}

void sync_file(const fs::path& path) { fsync_path(path, O_RDONLY, path); }

void rename_durably(const fs::path& from, const fs::path& to) {
  if (::rename(from.c_str(), to.c_str()) != 0) {
    const int err = errno;
    fail(to, "rename from '" + from.string() + "' failed: " + errno_text(err));
  }
  fsync_path(to.has_parent_path() ? to.parent_path() : ".", O_RDONLY | O_DIRECTORY, to);
}

void remove_durably(const fs::path& path) {
  if (::unlink(path.c_str()) != 0) {
    const int err = errno;
    if (err == ENOENT) return;
    throw std::runtime_error("cannot remove '" + path.string() + "': " + errno_text(err));
  }
  fsync_path(path.has_parent_path() ? path.parent_path() : ".", O_RDONLY | O_DIRECTORY, path);
}

size_t remove_stale_temporaries(const fs::path& folder) {
  size_t removed = 0;
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_regular_file(ec) && is_temporary_name(it->path().filename().string())) {
      removed += fs::remove(it->path(), ec) ? 1 : 0;
    }
  }
  return removed;
}

}  // namespace dxct::storage
