#include "pipeline/run_folder.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "core/error.h"

namespace ofsfuse::pipeline {
namespace {
namespace fs = std::filesystem;

class RunFolderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("ofsfuse_run_folder_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  void Touch(const std::string& name) { std::ofstream((dir_ / name).string()) << "x\n"; }
  // The InputError message of scanning the folder ("" when it does not throw).
  std::string ErrorOf() {
    try {
      ScanRunFolder(dir_.string());
    } catch (const InputError& e) {
      return e.what();
    }
    return "";
  }
  fs::path dir_;
};

TEST_F(RunFolderTest, MissingRequiredFilesAreNamed) {
  EXPECT_NE(ErrorOf().find((dir_ / "rig.yaml").string() + ": missing"), std::string::npos)
      << ErrorOf();
  Touch("rig.yaml");
  EXPECT_NE(ErrorOf().find((dir_ / "ofs.csv").string() + ": missing"), std::string::npos)
      << ErrorOf();
  Touch("ofs.csv");
  const std::string e = ErrorOf();
  EXPECT_NE(e.find((dir_ / "camera.csv").string() + ": missing"), std::string::npos) << e;
  EXPECT_NE(e.find("frames.csv"), std::string::npos) << e;
  Touch("frames.csv");
  EXPECT_NE(ErrorOf().find((dir_ / "camera.yaml").string() + ": missing"), std::string::npos)
      << ErrorOf();
  Touch("camera.yaml");
  EXPECT_NE(ErrorOf().find((dir_ / "markers.yaml").string() + ": missing"), std::string::npos)
      << ErrorOf();
  Touch("markers.yaml");
  EXPECT_EQ(ErrorOf(), "");
}

TEST_F(RunFolderTest, NotADirectory) {
  const std::string p = (dir_ / "nope").string();
  try {
    ScanRunFolder(p);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(p + ": not a directory"), std::string::npos);
  }
}

TEST_F(RunFolderTest, ClassifiesCameraSources) {
  for (const char* f : {"rig.yaml", "ofs.csv", "camera.yaml", "markers.yaml"}) Touch(f);
  Touch("video.mkv");
  RunFolder r = ScanRunFolder(dir_.string());
  EXPECT_EQ(r.camera_source, CameraSource::kVideo);
  EXPECT_EQ(r.video, (dir_ / "video.mkv").string());
  EXPECT_EQ(r.video_times, "");
  Touch("video_times.csv");
  EXPECT_EQ(ScanRunFolder(dir_.string()).video_times, (dir_ / "video_times.csv").string());
  Touch("frames.csv");  // frames take precedence over a video
  EXPECT_EQ(ScanRunFolder(dir_.string()).camera_source, CameraSource::kFrames);
  Touch("camera.csv");  // and camera.csv over both, with a note
  r = ScanRunFolder(dir_.string());
  EXPECT_EQ(r.camera_source, CameraSource::kCameraCsv);
  EXPECT_EQ(r.notes.size(), 1u);
  EXPECT_EQ(r.truth, "");
  Touch("truth.csv");
  Touch("smoother.yaml");
  Touch("motions.csv");
  r = ScanRunFolder(dir_.string());
  EXPECT_EQ(r.truth, (dir_ / "truth.csv").string());
  EXPECT_EQ(r.smoother_yaml, (dir_ / "smoother.yaml").string());
  EXPECT_EQ(r.motions, (dir_ / "motions.csv").string());
}

TEST_F(RunFolderTest, CameraCsvAloneNeedsNoIntrinsics) {
  for (const char* f : {"rig.yaml", "ofs.csv", "camera.csv"}) Touch(f);
  const RunFolder r = ScanRunFolder(dir_.string());
  EXPECT_EQ(r.camera_source, CameraSource::kCameraCsv);
  EXPECT_TRUE(r.notes.empty());
  EXPECT_EQ(r.camera_yaml, "");
}

}  // namespace
}  // namespace ofsfuse::pipeline
