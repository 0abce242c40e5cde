#include "storage/atomic_file.h"

#include <sys/stat.h>
#include <unistd.h>

#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "tests/support/temp_dir_test.h"

namespace dxct::storage {
namespace {

namespace fs = std::filesystem;

class AtomicFileTest : public dxct::test_support::TempDirTest {
 protected:
  static std::string slurp(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
  }
  size_t entry_count() const {
    size_t n = 0;
    for (const auto& entry : fs::directory_iterator(dir_)) {
      (void)entry;
      ++n;
    }
    return n;
  }
};

TEST_F(AtomicFileTest, RemovesOnlyStaleTemporaries) {
  for (const char* name : {"a.tif", "b.tif.tmp-abc123.tif", "c.json.tmp-zz9zz9.json", "d.tmp-abc123",
                           "e.tif.tmp-abc12.tif", "f.tif.tmp-abc123.png", "g.tif.tmp-ABC123.tif"}) {
    std::ofstream(dir_ / name) << "x";
  }
  fs::create_directories(dir_ / "sub");
  std::ofstream(dir_ / "sub" / "h.tif.tmp-abc123.tif") << "x";
  EXPECT_EQ(remove_stale_temporaries(dir_), 3u);  // b, c and d
  for (const char* kept : {"a.tif", "e.tif.tmp-abc12.tif", "f.tif.tmp-abc123.png", "g.tif.tmp-ABC123.tif",
                           "sub/h.tif.tmp-abc123.tif"}) {
    EXPECT_TRUE(fs::exists(dir_ / kept)) << kept;
  }
  EXPECT_EQ(remove_stale_temporaries(dir_ / "missing"), 0u);
}

TEST_F(AtomicFileTest, WritesText) {
  write_text_atomic(dir_ / "a.json", "{\"x\": 1}\n");
  EXPECT_EQ(slurp(dir_ / "a.json"), "{\"x\": 1}\n");
  EXPECT_EQ(entry_count(), 1u);  // no temporary file left behind
}

TEST_F(AtomicFileTest, ReplacesExistingFile) {
  write_text_atomic(dir_ / "a.txt", "old");
  write_text_atomic(dir_ / "a.txt", "new content");
  EXPECT_EQ(slurp(dir_ / "a.txt"), "new content");
  EXPECT_EQ(entry_count(), 1u);
}

TEST_F(AtomicFileTest, TemporaryIsBesideTargetAndKeepsExtension) {
  fs::path seen;
  write_atomic(dir_ / "proj.tif", [&](const fs::path& tmp) {
    seen = tmp;
    std::ofstream(tmp) << "x";
  });
  EXPECT_EQ(seen.parent_path(), dir_);
  EXPECT_EQ(seen.extension(), ".tif");
  EXPECT_NE(seen.filename(), "proj.tif");
  EXPECT_FALSE(fs::exists(seen));
  EXPECT_EQ(slurp(dir_ / "proj.tif"), "x");
}

TEST_F(AtomicFileTest, NewFileHonoursUmaskNotPrivateMode) {
  const mode_t old = ::umask(022);
  write_text_atomic(dir_ / "m.txt", "x");
  ::umask(old);
  struct stat info {};
  ASSERT_EQ(::stat((dir_ / "m.txt").c_str(), &info), 0);
  EXPECT_EQ(info.st_mode & 0777, 0644u);
}

TEST_F(AtomicFileTest, FailingWriterLeavesOldFileAndNoTemporary) {
  write_text_atomic(dir_ / "a.txt", "old");
  try {
    write_atomic(dir_ / "a.txt", [](const fs::path& tmp) {
      std::ofstream(tmp) << "half a fi";
      throw std::runtime_error("No space left on device");
    });
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("a.txt"), std::string::npos) << message;
    EXPECT_NE(message.find("No space left on device"), std::string::npos)
        << message;
  }
  EXPECT_EQ(slurp(dir_ / "a.txt"), "old");
  EXPECT_EQ(entry_count(), 1u);
}

TEST_F(AtomicFileTest, MissingFolderNamesPathAndReason) {
  const fs::path target = dir_ / "no_such_folder" / "a.txt";
  try {
    write_text_atomic(target, "x");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(target.string()), std::string::npos) << message;
    EXPECT_NE(message.find("No such file or directory"), std::string::npos)
        << message;
  }
  EXPECT_FALSE(fs::exists(dir_ / "no_such_folder"));
}

TEST_F(AtomicFileTest, FolderThatIsAFileGivesNotADirectory) {
  std::ofstream(dir_ / "plain") << "x";
  try {
    write_text_atomic(dir_ / "plain" / "a.txt", "x");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("Not a directory"),
              std::string::npos)
        << e.what();
  }
}

TEST_F(AtomicFileTest, UnwritableFolderGivesPermissionDenied) {
  if (::geteuid() == 0) {
    GTEST_SKIP() << "root ignores folder permissions";
  }
  const fs::path locked = dir_ / "locked";
  fs::create_directories(locked);
  fs::permissions(locked, fs::perms::owner_read | fs::perms::owner_exec);
  try {
    write_text_atomic(locked / "a.txt", "x");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("Permission denied"), std::string::npos)
        << message;
    EXPECT_NE(message.find("writable"), std::string::npos) << message;
  }
  fs::permissions(locked, fs::perms::owner_all);
  EXPECT_TRUE(fs::is_empty(locked));
}

TEST_F(AtomicFileTest, RenameOntoFolderFailsAndCleansUp) {
  fs::create_directories(dir_ / "taken" / "inner");
  EXPECT_THROW(write_text_atomic(dir_ / "taken", "x"), std::runtime_error);
  EXPECT_EQ(entry_count(), 1u);  // only the folder; temporary removed
  EXPECT_TRUE(fs::is_directory(dir_ / "taken"));
}

}  // namespace
}  // namespace dxct::storage
