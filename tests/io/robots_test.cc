// Multi-robot camera files (io/robots.h): camera.csv with a robot column, camera_frames.csv,
// relative.csv; FILE:LINE:COLUMN messages on malformed input; exact round trips.
#include "io/robots.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "core/error.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace {

using ::testing::HasSubstr;

template <class F>
std::string ErrorOf(F f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

std::string CameraError(const std::string& text) {
  return ErrorOf([&] { ParseRobotCameraCsv(text, "c.csv"); });
}
std::string FramesError(const std::string& text) {
  return ErrorOf([&] { ParseCameraFramesCsv(text, "f.csv"); });
}

TEST(RobotCameraCsv, ParsesRowsOfSeveralRobotsSharingFrameTimes) {
  const auto fixes = ParseRobotCameraCsv(
      "t,x,y,yaw,robot\n0.5,1,-2,0.1,a\n0.5,0.2,0.3,-0.2,b\n1.5,1.1,-2,0.1,a\n1.5,0.3,0.3,4.0,b\n",
      "c.csv");
  ASSERT_EQ(fixes.size(), 4u);
  EXPECT_EQ(fixes[0].robot, "a");
  EXPECT_EQ(fixes[1].robot, "b");
  EXPECT_DOUBLE_EQ(fixes[1].fix.t, 0.5);
  EXPECT_DOUBLE_EQ(fixes[2].fix.T_GB.x(), 1.1);
  EXPECT_NEAR(fixes[3].fix.T_GB.yaw(), 4.0 - 2.0 * kPi, 1e-15);  // wrapped as camera.csv
  EXPECT_FALSE(fixes[0].fix.has_cov);
}

TEST(RobotCameraCsv, RoundTripIsExactWithCovariance) {
  std::vector<RobotFix> fixes(3);
  for (int k = 0; k < 3; ++k) {
    fixes[k].robot = k == 1 ? "r1" : "r0";
    fixes[k].fix.t = k == 2 ? 1.0 / 3.0 : 0.1;
    fixes[k].fix.T_GB = SE2d(0.1 * k + 1e-17, -0.3, 0.7 * k);
    fixes[k].fix.has_cov = true;
    fixes[k].fix.cov = Cov3::Identity() * (1e-6 * (k + 1));
    fixes[k].fix.cov(0, 1) = fixes[k].fix.cov(1, 0) = 1e-7;
  }
  const std::string text = RobotCameraCsvText("c.csv", fixes);
  EXPECT_THAT(text, HasSubstr(",robot\n"));
  const auto back = ParseRobotCameraCsv(text, "c.csv");
  ASSERT_EQ(back.size(), 3u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(back[k].robot, fixes[k].robot);
    EXPECT_EQ(back[k].fix.t, fixes[k].fix.t);
    EXPECT_EQ(back[k].fix.T_GB.x(), fixes[k].fix.T_GB.x());
    EXPECT_EQ(back[k].fix.T_GB.yaw(), fixes[k].fix.T_GB.yaw());
    EXPECT_EQ(back[k].fix.cov, fixes[k].fix.cov);
  }
  EXPECT_EQ(RobotCameraCsvText("c.csv", back), text);
}

TEST(RobotCameraCsv, MalformedFilesNameLineAndColumn) {
  EXPECT_THAT(CameraError(""), HasSubstr("c.csv:1:1:"));
  EXPECT_THAT(CameraError("t,x,y,yaw\n0,0,0,0\n"), HasSubstr("c.csv:1:1: header: expected a 'robot'"));
  EXPECT_THAT(CameraError("t,robot,x,y,yaw\n"), HasSubstr("c.csv:1:3: header: expected 'robot' as the last"));
  EXPECT_THAT(CameraError("t,x,y,yaw,robot\n0,0,0,0,a b\n"),
              HasSubstr("c.csv:2:9: field 'robot': expected a robot name"));
  EXPECT_THAT(CameraError("t,x,y,yaw,robot\n0,0,0,0,\n"), HasSubstr("c.csv:2:9: field 'robot'"));
  // Per robot t must increase; another robot at the same t is a frame.
  EXPECT_THAT(CameraError("t,x,y,yaw,robot\n1,0,0,0,a\n1,0,0,0,b\n1,0,0,0,a\n"),
              HasSubstr("c.csv:4:1: field 't': expected a time after the previous row's 1"));
  EXPECT_THAT(CameraError("t,x,y,yaw,robot\n1,0,zz,0,a\n"), HasSubstr("c.csv:2:5: field 'y'"));
  EXPECT_THAT(CameraError("t,x,y,yaw,robot\n1,0,0,0\n"), HasSubstr("c.csv:2:"));
  EXPECT_THAT(CameraError("t,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw,robot\n"
                          "1,0,0,0,1,2,0,1,0,1,a\n"),
              HasSubstr("positive definite"));
  EXPECT_THAT(CameraError("t,x,y,yaw,var_x,robot\n"), HasSubstr("six covariance"));
}

// With the run's robots (rig_<robot>.yaml): another robot's row fails at its robot field.
TEST(RobotCameraCsv, ARobotNotOfTheRunIsAnErrorAtItsField) {
  const std::string text = "t,x,y,yaw,robot\n0.5,1,-2,0.1,a\n0.5,0.2,0.3,-0.2,zz\n";
  EXPECT_EQ(ParseRobotCameraCsv(text, "c.csv").size(), 2u);
  EXPECT_EQ(ParseRobotCameraCsv(text, "c.csv", {"a", "zz"}).size(), 2u);
  const std::string e = ErrorOf([&] { ParseRobotCameraCsv(text, "c.csv", {"a", "b"}); });
  EXPECT_THAT(e, HasSubstr("c.csv:3:18: field 'robot': expected a robot of the run (a, b: "
                           "rig_<robot>.yaml), got 'zz'"));
}

TEST(RobotCameraCsv, DetectsTheRobotColumn) {
  EXPECT_TRUE(CameraCsvHasRobotColumn("t,x,y,yaw,robot\n"));
  EXPECT_FALSE(CameraCsvHasRobotColumn("t,x,y,yaw\n1,2,3,4\n"));
  EXPECT_FALSE(CameraCsvHasRobotColumn(""));
  // A one-robot reader refuses the column: one-robot tools never misread a multi-robot file.
  EXPECT_THROW(ParseCameraCsv("t,x,y,yaw,robot\n0,0,0,0,a\n", "c.csv"), InputError);
}

TEST(CameraFramesCsv, RoundTripAndErrors) {
  std::vector<FrameError> frames(2);
  frames[0].t = 0.05;
  frames[0].cov = Cov3::Identity() * 2.25e-6;
  frames[1].t = 1.05;
  frames[1].cov = frames[0].cov;
  frames[1].cov(2, 2) = 3.0e-6;
  const std::string text = CameraFramesCsvText("f.csv", frames);
  const auto back = ParseCameraFramesCsv(text, "f.csv");
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].cov, frames[1].cov);
  EXPECT_EQ(back[1].t, 1.05);
  const std::string h = "t,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw\n";
  EXPECT_THAT(FramesError(""), HasSubstr("f.csv:1:1:"));
  EXPECT_THAT(FramesError("t,var_x\n"), HasSubstr("f.csv:1:1: header: missing column 'cov_xy'"));
  EXPECT_THAT(FramesError(h.substr(0, h.size() - 1) + ",extra\n"),
              HasSubstr("f.csv:1:48: header: unknown column"));
  EXPECT_THAT(FramesError(h + "1,1,0,0,1,0,1\n0.5,1,0,0,1,0,1\n"),
              HasSubstr("f.csv:3:1: field 't': expected a time after"));
  EXPECT_THAT(FramesError(h + "1,1,0,0,-1,0,1\n"), HasSubstr("f.csv:2:3: fields 'var_x'..'var_yaw'"));
  EXPECT_THAT(FramesError(h + "1,1,0,0,nan,0,1\n"), HasSubstr("f.csv:2:9: field 'var_y'"));
  EXPECT_THAT(FramesError(h + "1,1,0,0,1,0\n"), HasSubstr("f.csv:2:"));
}

TEST(RelativeCsv, WritesTheDocumentedColumns) {
  RelativeRow r;
  r.t = 0.5;
  r.from = "r0";
  r.to = "r1";
  r.T = SE2d(0.25, -0.5, 0.125);
  r.cov = Cov3::Identity() * 0.5;
  EXPECT_EQ(RelativeCsvText("rel.csv", {r}, false), "t,from,to,x,y,yaw\n0.5,r0,r1,0.25,-0.5,0.125\n");
  EXPECT_EQ(RelativeCsvText("rel.csv", {r}, true),
            "t,from,to,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw\n"
            "0.5,r0,r1,0.25,-0.5,0.125,0.5,0,0,0.5,0,0.5\n");
}

TEST(SharedJacobian, IsTheDerivativeOfTheLeftPerturbation) {
  const SE2d T(0.3, -0.7, 0.4);
  const Cov3 J = SharedJacobian(T);
  const double h = 1e-7;
  for (int i = 0; i < 3; ++i) {
    Eigen::Vector3d d = Eigen::Vector3d::Zero();
    d(i) = h;
    const SE2d moved = SE2d(d(0), d(1), d(2)) * T;
    const Eigen::Vector3d num((moved.x() - T.x()) / h, (moved.y() - T.y()) / h,
                              WrapAngle(moved.yaw() - T.yaw()) / h);
    EXPECT_NEAR((num - J.col(i)).norm(), 0.0, 1e-6) << i;
  }
}

}  // namespace
}  // namespace ofsfuse::io
