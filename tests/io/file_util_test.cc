// WriteFileAtomic, ReadFile and the JSON sidecar.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "core/error.h"
#include "io/files.h"
#include "tests/io/io_test_util.h"

namespace ofsfuse::io {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

TEST(WriteFileAtomic, WritesReplacesAndLeavesNoTmp) {
  const fs::path dir = TempDir();
  const std::string path = (dir / "a.txt").string();
  WriteFileAtomic(path, "first\n");
  EXPECT_EQ(ReadFile(path), "first\n");
  const std::string binary("x\0y\r\n", 5);
  WriteFileAtomic(path, binary);
  EXPECT_EQ(ReadFile(path), binary);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(WriteFileAtomic, ThrowsAndLeavesNothingInAMissingDirectory) {
  const fs::path dir = TempDir();
  const std::string path = (dir / "no_such_dir" / "a.txt").string();
  EXPECT_THROW(WriteFileAtomic(path, "x"), std::runtime_error);
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  // A writer that goes through it fails the same way.
  Trajectory traj;
  traj.points.resize(1);
  EXPECT_THROW(WriteTrajectoryCsv(path, traj), std::runtime_error);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(WriteFileAtomic, FailedRenameKeepsTheOldFileAndRemovesTmp) {
  const fs::path dir = TempDir();
  // The target is a non-empty directory: rename(2) fails after the .tmp was written.
  const fs::path target = dir / "out";
  fs::create_directories(target / "inside");
  EXPECT_THROW(WriteFileAtomic(target.string(), "x"), std::runtime_error);
  EXPECT_TRUE(fs::is_directory(target / "inside"));
  EXPECT_FALSE(fs::exists(target.string() + ".tmp"));
  fs::remove_all(dir);
}

TEST(ReadFile, MissingFileIsAnInputError) {
  try {
    ReadFile("/nonexistent/ofs.csv");
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent/ofs.csv: cannot open"));
  }
  EXPECT_THROW(ReadOfsCsv("/nonexistent/ofs.csv"), InputError);
}

TEST(Sidecar, HoldsProgramVersionConfigAndSummary) {
  const fs::path dir = TempDir();
  const std::string out = (dir / "traj.csv").string();
  WriteSidecarJson(out, {{"window", 2.5}, {"bias", "scale"}}, {{"rmse_m", 0.004}});
  const nlohmann::json j = nlohmann::json::parse(ReadFile(out + ".json"));
  EXPECT_EQ(j.at("program"), "ofsfuse");
  EXPECT_FALSE(j.at("version").get<std::string>().empty());
  EXPECT_EQ(j.at("config").at("window"), 2.5);
  EXPECT_EQ(j.at("config").at("bias"), "scale");
  EXPECT_EQ(j.at("summary").at("rmse_m"), 0.004);
  EXPECT_FALSE(fs::exists(out + ".json.tmp"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::io
