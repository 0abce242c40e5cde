// The result folder (apps/dxct/outputs.h): files replaced as one, the old
// result kept when a run fails while writing; --out checked before a run.
#include "apps/dxct/outputs.h"

#include <fcntl.h>
#include <linux/fs.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <utility>

#include <gtest/gtest.h>

#include "storage/atomic_file.h"
#include "tests/support/temp_dir_test.h"

namespace dxct::apps {
namespace {

namespace fs = std::filesystem;

using ResultFolderTest = dxct::test_support::TempDirTest;

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

bool has_staging(const fs::path& folder) {
  for (const auto& entry : fs::directory_iterator(folder)) {
    if (entry.path().filename().string().rfind(".staging-", 0) == 0) return true;
  }
  return false;
}

// Sets or clears a file's immutable attribute (chattr +i): the kernel then
// refuses to rename it, even for root, which makes a commit's move fail
// midway. False where the file system or the user may not set it.
bool set_immutable(const fs::path& path, bool on) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK);
  if (fd < 0) return false;
  int flags = 0;
  bool ok = ::ioctl(fd, FS_IOC_GETFLAGS, &flags) == 0;
  if (ok) {
    flags = on ? (flags | FS_IMMUTABLE_FL) : (flags & ~FS_IMMUTABLE_FL);
    ok = ::ioctl(fd, FS_IOC_SETFLAGS, &flags) == 0;
  }
  ::close(fd);
  return ok;
}

// A 3D run's result: labels.tif, the three previews, summary.json.
void write_old_result(const fs::path& folder) {
  ResultFolder old(folder);
  for (const char* name : {"labels.tif", "labels_axial.png", "labels_coronal.png", "labels_sagittal.png"}) {
    storage::write_text_atomic(old.staging() / name, std::string("old ") + name);
  }
  storage::write_text_atomic(old.staging() / "summary.json", "old summary");
  old.commit();
}

TEST_F(ResultFolderTest, CommitReplacesTheFilesAndRemovesAnOlderRunsOthers) {
  const fs::path out = dir_ / "out";
  write_old_result(out);
  std::ofstream(out / "notes.txt") << "the user's own file";
  ResultFolder next(out);
  storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
  storage::write_text_atomic(next.staging() / "labels.png", "new preview");
  storage::write_text_atomic(next.staging() / "summary.json", "new summary");
  // Nothing has changed before the commit.
  EXPECT_EQ(read_text(out / "labels.tif"), "old labels.tif");
  EXPECT_EQ(read_text(out / "summary.json"), "old summary");
  next.commit();
  EXPECT_EQ(read_text(out / "labels.tif"), "new labels");
  EXPECT_EQ(read_text(out / "labels.png"), "new preview");
  EXPECT_EQ(read_text(out / "summary.json"), "new summary");
  // The 3D run's previews do not describe the new labels.
  for (const char* stale : {"labels_axial.png", "labels_coronal.png", "labels_sagittal.png"}) {
    EXPECT_FALSE(fs::exists(out / stale)) << stale;
  }
  EXPECT_EQ(read_text(out / "notes.txt"), "the user's own file");
  EXPECT_FALSE(has_staging(out));
}

TEST_F(ResultFolderTest, ARunThatFailsWhileWritingLeavesTheOldResult) {
  const fs::path out = dir_ / "out";
  write_old_result(out);
  try {
    ResultFolder next(out);
    storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
    throw std::runtime_error("disk full");  // before the previews and the summary
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(read_text(out / "labels.tif"), "old labels.tif");
  EXPECT_EQ(read_text(out / "labels_axial.png"), "old labels_axial.png");
  EXPECT_EQ(read_text(out / "summary.json"), "old summary");
  EXPECT_FALSE(has_staging(out));
}

// A file made immutable for one scope: its flag is cleared however the
// scope ends, so the temporary folder can be removed.
class Immutable {
 public:
  explicit Immutable(fs::path path) : path_(std::move(path)), set_(set_immutable(path_, true)) {}
  ~Immutable() {
    if (set_) {
      EXPECT_TRUE(set_immutable(path_, false)) << path_;
    }
  }
  Immutable(const Immutable&) = delete;
  Immutable& operator=(const Immutable&) = delete;
  bool set() const { return set_; }

 private:
  fs::path path_;
  bool set_;
};

// A move that fails midway (here one the kernel refuses: an immutable file)
// puts back what had moved: the old result whole, the new files in the
// staging folder, which goes with the run. Runs only where this process may
// set the immutable attribute (CAP_LINUX_IMMUTABLE, as root normally has,
// on ext4, xfs, btrfs, ...); skipped elsewhere.
TEST_F(ResultFolderTest, AMoveThatFailsMidwayPutsThePreviousResultBack) {
  // The old result has no labels.png and no confidence.tif, so whichever of
  // the two moves in first (the staging folder's listing order) has to be
  // taken out again when the other cannot follow.
  for (const std::string stuck_name : {"labels_sagittal.png", "labels.png", "confidence.tif"}) {
    const bool setting_aside = stuck_name == "labels_sagittal.png";  // an old file no new one replaces
    const fs::path out = dir_ / stuck_name;
    write_old_result(out);  // 3D: labels.tif, three previews, summary.json
    std::ofstream(out / "notes.txt") << "the user's own file";
    {
      ResultFolder next(out);
      storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
      storage::write_text_atomic(next.staging() / "labels.png", "new preview");
      storage::write_text_atomic(next.staging() / "confidence.tif", "new confidence");
      storage::write_text_atomic(next.staging() / "summary.json", "new summary");
      const Immutable stuck(setting_aside ? out / stuck_name : next.staging() / stuck_name);
      if (!stuck.set()) GTEST_SKIP() << "this process may not set the immutable attribute here";
      try {
        next.commit();
        ADD_FAILURE() << "the commit moved an immutable file";
      } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("the previous result is as it was"), std::string::npos) << e.what();
      }
    }
    EXPECT_EQ(read_text(out / "summary.json"), "old summary") << stuck_name;
    for (const char* name : {"labels.tif", "labels_axial.png", "labels_coronal.png", "labels_sagittal.png"}) {
      EXPECT_EQ(read_text(out / name), std::string("old ") + name) << stuck_name;
    }
    EXPECT_FALSE(fs::exists(out / "labels.png")) << stuck_name;
    EXPECT_FALSE(fs::exists(out / "confidence.tif")) << stuck_name;
    EXPECT_EQ(read_text(out / "notes.txt"), "the user's own file");
    EXPECT_FALSE(has_staging(out)) << stuck_name;
  }
}

TEST_F(ResultFolderTest, ATargetThatIsAFolderIsRefusedBeforeAnythingMoves) {
  const fs::path out = dir_ / "out";
  write_old_result(out);
  fs::create_directories(out / "labels.png");
  ResultFolder next(out);
  storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
  storage::write_text_atomic(next.staging() / "labels.png", "new preview");
  storage::write_text_atomic(next.staging() / "summary.json", "new summary");
  try {
    next.commit();
    FAIL() << "a folder named labels.png was replaced";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("labels.png' is not a file"), std::string::npos) << e.what();
  }
  EXPECT_EQ(read_text(out / "labels.tif"), "old labels.tif");
  EXPECT_EQ(read_text(out / "summary.json"), "old summary");
}

// A folder named like an older run's file (here labels_axial.png) is not
// that run's file: the commit leaves it and what it holds alone.
TEST_F(ResultFolderTest, AFolderNamedLikeAnOlderRunsFileIsLeftAlone) {
  const fs::path out = dir_ / "out";
  write_old_result(out);
  fs::remove(out / "labels_axial.png");
  fs::create_directories(out / "labels_axial.png");
  std::ofstream(out / "labels_axial.png" / "keep.txt") << "the user's";
  ResultFolder next(out);
  storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
  storage::write_text_atomic(next.staging() / "summary.json", "new summary");
  next.commit();
  EXPECT_EQ(read_text(out / "labels.tif"), "new labels");
  EXPECT_EQ(read_text(out / "labels_axial.png" / "keep.txt"), "the user's");
  EXPECT_FALSE(fs::exists(out / "labels_coronal.png"));
  EXPECT_EQ(read_text(out / "summary.json"), "new summary");
  EXPECT_FALSE(has_staging(out));
}

// Without an older result (no summary.json) the folder's files are the
// user's: none is removed, whatever its name.
TEST_F(ResultFolderTest, AFolderWithoutAnOlderResultKeepsItsFiles) {
  const fs::path out = dir_ / "out";
  fs::create_directories(out);
  std::ofstream(out / "comparison.png") << "the user's figure";
  ResultFolder next(out);
  storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
  storage::write_text_atomic(next.staging() / "summary.json", "new summary");
  next.commit();
  EXPECT_EQ(read_text(out / "comparison.png"), "the user's figure");
  EXPECT_EQ(read_text(out / "labels.tif"), "new labels");
}

TEST_F(ResultFolderTest, AKilledRunsStagingFolderIsRemovedAndASummaryIsRequired) {
  const fs::path out = dir_ / "out";
  // A run that is still writing (here, in this process) keeps its staging folder.
  ResultFolder writing(out);
  const fs::path running = writing.staging();
  fs::create_directories(out / ".staging-abc123");
  std::ofstream(out / ".staging-abc123" / "labels.tif") << "half written";
  fs::create_directories(out / ".staging-1-abcdef");  // pid 1 is not a dxct run, but lives: kept
  // This PID's name, not made by this process: an earlier process with the
  // same PID left it (a restarted container), so it goes.
  fs::create_directories(out / (".staging-" + std::to_string(::getpid()) + "-abcdef"));
  EXPECT_EQ(remove_stale_staging(out), 2u);
  EXPECT_TRUE(fs::exists(running));
  fs::create_directories(out / ".staging-abc123");
  ResultFolder next(out);
  EXPECT_FALSE(fs::exists(out / ".staging-abc123"));
  EXPECT_TRUE(fs::exists(running));
  storage::write_text_atomic(next.staging() / "labels.tif", "new labels");
  EXPECT_THROW(next.commit(), std::logic_error);
  EXPECT_FALSE(fs::exists(out / "labels.tif"));
}

// A run killed during its commit's moves leaves a folder without
// summary.json; the next ResultFolder finishes that commit from the killed
// run's staging folder (its journal and staged files), so the folder holds
// one whole result again.
TEST_F(ResultFolderTest, ACommitKilledMidwayIsFinishedByTheNextRun) {
  for (const bool moving_in : {true, false}) {
    const fs::path out = dir_ / (moving_in ? "moving_in" : "setting_aside");
    write_old_result(out);  // 3D: labels.tif, three previews, summary.json
    std::ofstream(out / "notes.txt") << "the user's own file";
    const fs::path killed = out / ".staging-2147480000-abcdef";  // no such process
    fs::create_directories(killed / ".previous");
    std::ofstream(killed / ".commit") << "had_result 1\nlabels.tif\nlabels.png\nsummary.json\n";
    std::ofstream(killed / "labels.png") << "new preview";
    std::ofstream(killed / "summary.json") << "new summary";
    fs::rename(out / "summary.json", killed / ".previous" / "summary.json");
    if (moving_in) {
      // Every old file set aside, the new labels.tif moved in.
      for (const char* name : {"labels.tif", "labels_axial.png", "labels_coronal.png", "labels_sagittal.png"})
        fs::rename(out / name, killed / ".previous" / name);
      std::ofstream(out / "labels.tif") << "new labels";
    } else {
      // Killed while setting the old files aside: the new ones all staged.
      fs::rename(out / "labels_axial.png", killed / ".previous" / "labels_axial.png");
      std::ofstream(killed / "labels.tif") << "new labels";
    }
    ResultFolder next(out);
    EXPECT_FALSE(fs::exists(killed)) << moving_in;
    EXPECT_EQ(read_text(out / "summary.json"), "new summary");
    EXPECT_EQ(read_text(out / "labels.tif"), "new labels");
    EXPECT_EQ(read_text(out / "labels.png"), "new preview");
    for (const char* name : {"labels_axial.png", "labels_coronal.png", "labels_sagittal.png"})
      EXPECT_FALSE(fs::exists(out / name)) << name << " " << moving_in;
    EXPECT_EQ(read_text(out / "notes.txt"), "the user's own file");
  }
  // A commit that cannot be finished (a folder where a file goes) is kept,
  // its journal marked, and not tried again by later runs.
  {
    const fs::path blocked = dir_ / "blocked";
    write_old_result(blocked);
    const fs::path killed = blocked / ".staging-2147480000-abcdef";
    fs::create_directories(killed);
    std::ofstream(killed / ".commit") << "had_result 1\nlabels.png\nsummary.json\n";
    std::ofstream(killed / "labels.png") << "killed run's preview";
    std::ofstream(killed / "summary.json") << "killed run's summary";
    fs::create_directories(blocked / "labels.png" / "user");
    EXPECT_EQ(remove_stale_staging(blocked), 0u);
    EXPECT_TRUE(fs::exists(killed / ".commit-failed"));
    EXPECT_FALSE(fs::exists(killed / ".commit"));
    fs::remove_all(blocked / "labels.png");
    {
      ResultFolder later(blocked);  // does not retry it
      storage::write_text_atomic(later.staging() / "labels.tif", "later labels");
      storage::write_text_atomic(later.staging() / "summary.json", "later summary");
      later.commit();
    }
    ResultFolder again(blocked);
    EXPECT_EQ(read_text(blocked / "summary.json"), "later summary");
    EXPECT_EQ(read_text(killed / "labels.png"), "killed run's preview");
  }
  // A staging folder without a journal (killed before its commit) is only removed.
  const fs::path out = dir_ / "before";
  write_old_result(out);
  fs::create_directories(out / ".staging-2147480000-abcdef");
  std::ofstream(out / ".staging-2147480000-abcdef" / "summary.json") << "unfinished";
  EXPECT_EQ(remove_stale_staging(out), 1u);
  EXPECT_EQ(read_text(out / "summary.json"), "old summary");
}

TEST_F(ResultFolderTest, OutputFolderIsCheckedWithoutBeingCreated) {
  EXPECT_NO_THROW(check_output_folder(dir_ / "new" / "nested"));
  EXPECT_FALSE(fs::exists(dir_ / "new"));
  std::ofstream(dir_ / "a_file") << "x";
  auto message = [](const fs::path& out) {
    try {
      check_output_folder(out);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(message(dir_ / "a_file").find("is a file, not a folder"), std::string::npos);
  EXPECT_NE(message(dir_ / "a_file" / "out").find("is not a folder"), std::string::npos);
  EXPECT_NE(message("").find("--out is empty"), std::string::npos);
}

}  // namespace
}  // namespace dxct::apps
