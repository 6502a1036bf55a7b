// Trajectory CSV (t,x,y,yaw[,cov][,vx,vy,wz]) and TUM export.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <sstream>
#include <string>

#include "core/error.h"
#include "io/files.h"
#include "tests/io/io_test_util.h"

namespace ofsfuse::io {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

std::string ErrorOf(const std::string& text) {
  try {
    ParseTrajectoryCsv(text, "traj.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

Trajectory RandomTrajectory(std::mt19937* rng, int n, bool cov, bool vel) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Trajectory traj;
  traj.has_cov = cov;
  traj.has_vel = vel;
  double t = 1e9 * (1 + u(*rng));  // large epoch-like times keep all their digits too
  for (int k = 0; k < n; ++k) {
    TrajectoryPoint p;
    p.t = t;
    t += 0.01 * (1.0 + u(*rng));
    // Values of every magnitude, including tiny and huge ones and exact -0.
    const double scale = std::pow(10.0, std::floor(12 * u(*rng)));
    p.T_GB = SE2d(scale * u(*rng), k % 97 == 0 ? -0.0 : u(*rng), 4 * u(*rng));
    if (cov) {
      Eigen::Matrix3d L = Eigen::Matrix3d::Zero();
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < i; ++j) L(i, j) = 1e-4 * u(*rng);
        L(i, i) = 1e-3 * (1.5 + u(*rng));
      }
      p.cov = L * L.transpose();
    }
    if (vel) p.vel_B = Eigen::Vector3d(u(*rng), u(*rng), 1e-7 * u(*rng));
    traj.points.push_back(p);
  }
  return traj;
}

TEST(TrajectoryCsv, WriteReadRoundTripIsBitwiseExact) {
  const fs::path dir = TempDir();
  const std::string path = (dir / "traj.csv").string();
  int seed = 0;
  for (bool cov : {false, true}) {
    for (bool vel : {false, true}) {
      std::mt19937 rng(++seed);
      const Trajectory traj = RandomTrajectory(&rng, 2000, cov, vel);
      WriteTrajectoryCsv(path, traj);
      const Trajectory back = ReadTrajectoryCsv(path);
      ASSERT_EQ(back.has_cov, cov);
      ASSERT_EQ(back.has_vel, vel);
      ASSERT_EQ(back.points.size(), traj.points.size());
      for (size_t k = 0; k < traj.points.size(); ++k) {
        const TrajectoryPoint &a = traj.points[k], &b = back.points[k];
        ASSERT_EQ(b.t, a.t);
        ASSERT_EQ(b.T_GB.x(), a.T_GB.x());
        ASSERT_EQ(std::signbit(b.T_GB.y()), std::signbit(a.T_GB.y())) << k;  // -0 survives
        ASSERT_EQ(b.T_GB.y(), a.T_GB.y());
        ASSERT_EQ(b.T_GB.yaw(), a.T_GB.yaw());
        if (cov) {
          ASSERT_EQ(b.cov, a.cov);
        }
        if (vel) {
          ASSERT_EQ(b.vel_B, a.vel_B);
        }
      }
    }
  }
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(TrajectoryCsv, HeaderAndRowFormatterMatchTheWriter) {
  EXPECT_EQ(TrajectoryCsvHeader(false, true), "t,x,y,yaw,vx,vy,wz");
  EXPECT_EQ(TrajectoryCsvHeader(true, false),
            "t,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw");
  TrajectoryPoint p;
  p.t = 2.5;
  p.T_GB = SE2d(0.1, -3, 0.5);
  p.vel_B = Eigen::Vector3d(1, 0, -0.25);
  EXPECT_EQ(FormatTrajectoryRow(p, false, true), "2.5,0.1,-3,0.5,1,0,-0.25");
}

TEST(TrajectoryCsv, RejectsBadInput) {
  EXPECT_THAT(ErrorOf(""), HasSubstr("traj.csv:1:1: expected a header line"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n"), HasSubstr("traj.csv:2:1: expected at least one data row"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw,vx,vy\n0,0,0,0,0,0\n"),
              HasSubstr("traj.csv:1:11: header: expected all three velocity (vx,vy,wz) columns or "
                        "none, missing 'wz'"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw,z\n0,0,0,0,0\n"),
              HasSubstr("traj.csv:1:11: header: unknown column"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw,vx,vy,wz\n0,0,0,0,0,0,-inf\n"),
              HasSubstr("traj.csv:2:13: field 'wz': expected a finite number, got '-inf'"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n0,0,0,0\n1,0,0,0\n1,0,0,0\n"),
              HasSubstr("traj.csv:4:1: field 't': expected a time after the previous row's 1"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n0,0,0,0,0\n"),
              HasSubstr("traj.csv:2:9: expected 4 fields as in the header, found 5"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw\n"
                      "0,0,0,0,1,0,0,1,0,1\n1,0,0,0,1,0,2,1,0,1\n"),
              HasSubstr("traj.csv:3:9: fields 'var_x'..'var_yaw': expected a positive definite"));
}

TEST(TrajectoryCsv, WriterRejectsNonIncreasingTimeAndLeavesNoFile) {
  const fs::path dir = TempDir();
  Trajectory traj;
  traj.points.resize(2);
  traj.points[0].t = traj.points[1].t = 1.0;
  const std::string path = (dir / "traj.csv").string();
  EXPECT_THROW(WriteTrajectoryCsv(path, traj), std::invalid_argument);
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(Tum, WritesPositionAndYawQuaternion) {
  const fs::path dir = TempDir();
  Trajectory traj;
  traj.points.resize(2);
  traj.points[0].t = 0.5;
  traj.points[0].T_GB = SE2d(1.25, -2, kPi / 2);
  traj.points[1].t = 1.5;
  traj.points[1].T_GB = SE2d(0, 0, kPi);
  const std::string path = (dir / "traj.tum").string();
  WriteTum(path, traj);
  std::istringstream in(ReadFile(path));
  double t, x, y, z, qx, qy, qz, qw;
  ASSERT_TRUE(in >> t >> x >> y >> z >> qx >> qy >> qz >> qw);
  EXPECT_EQ(t, 0.5);
  EXPECT_EQ(x, 1.25);
  EXPECT_EQ(y, -2.0);
  EXPECT_EQ(z, 0.0);
  EXPECT_EQ(qx, 0.0);
  EXPECT_EQ(qy, 0.0);
  EXPECT_NEAR(qz, std::sqrt(0.5), 1e-15);  // 90 deg about +z
  EXPECT_NEAR(qw, std::sqrt(0.5), 1e-15);
  ASSERT_TRUE(in >> t >> x >> y >> z >> qx >> qy >> qz >> qw);
  EXPECT_NEAR(qz, 1.0, 1e-15);  // yaw pi
  EXPECT_NEAR(qw, 0.0, 1e-15);
  EXPECT_FALSE(in >> t);  // two lines, no header
  fs::remove_all(dir);
}

TEST(TrajectoryCsv, CheckRunAcceptsWhatTheWriterWrites) {
  if (!CheckRunAvailable()) GTEST_SKIP() << "no /usr/bin/python3 or " << CheckRunScript();
  const fs::path dir = TempDir();
  std::mt19937 rng(9);
  const fs::path path = dir / "traj.csv";
  WriteTrajectoryCsv(path.string(), RandomTrajectory(&rng, 300, true, true));
  EXPECT_EQ(CheckRun("traj", path), 0) << "see " << path << ".check";
  fs::remove_all(dir);
}


// Regression (fuzz/trajectory_csv_fuzz.cc, tests/regression/trajectory_csv/): a huge finite yaw
// came out of the reader far outside (-pi, pi] (yaw 1.1e98 -> ~1e82), and read back as another
// value after FormatTrajectoryRow. The reader must reduce it exactly: remainder(yaw, 2 pi).
TEST(TrajectoryCsv, HugeYawIsWrappedExactlyAndRoundTrips) {
  // The fuzzer's yaw was "0111...1" (99 ones).
  const std::string yaw_texts[] = {"0" + std::string(99, '1'), "-1.5954844401126165e258",
                                   "5.7631583201632915e215", "1e300", "-1e17"};
  double yaws[5];
  std::string text = "t,x,y,yaw\n";
  for (int k = 0; k < 5; ++k) {
    yaws[k] = std::strtod(yaw_texts[k].c_str(), nullptr);
    text += std::to_string(k) + ",0,0," + yaw_texts[k] + "\n";
  }
  const Trajectory traj = ParseTrajectoryCsv(text, "traj.csv");
  ASSERT_EQ(traj.points.size(), 5u);
  std::string again = TrajectoryCsvHeader(false, false) + "\n";
  for (int k = 0; k < 5; ++k) {
    const double yaw = traj.points[k].T_GB.yaw();
    EXPECT_GT(yaw, -kPi) << yaws[k];
    EXPECT_LE(yaw, kPi) << yaws[k];
    EXPECT_EQ(yaw, std::remainder(yaws[k], 2 * kPi)) << yaws[k];  // none is an odd multiple of pi
    again += FormatTrajectoryRow(traj.points[k], false, false) + "\n";
  }
  const Trajectory back = ParseTrajectoryCsv(again, "again.csv");
  for (int k = 0; k < 5; ++k) EXPECT_EQ(back.points[k].T_GB.yaw(), traj.points[k].T_GB.yaw());
}

std::string TumErrorOf(const std::string& text) {
  try {
    ParseTum(text, "traj.tum");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

// What TumText writes, ParseTum reads back: t, x, y exactly (shortest round trip), yaw to a few
// ulp (through sin/cos of yaw/2 and atan2), over random poses with every yaw.
TEST(Tum, ReadBackOfTheWriterIsExactToRounding) {
  std::mt19937 rng(5);
  const Trajectory traj = RandomTrajectory(&rng, 2000, false, false);
  const Trajectory back = ParseTum(TumText(traj), "traj.tum");
  ASSERT_EQ(back.points.size(), traj.points.size());
  EXPECT_FALSE(back.has_cov);
  EXPECT_FALSE(back.has_vel);
  for (size_t k = 0; k < traj.points.size(); ++k) {
    const TrajectoryPoint &a = traj.points[k], &b = back.points[k];
    ASSERT_EQ(a.t, b.t);
    ASSERT_EQ(a.T_GB.x(), b.T_GB.x());
    ASSERT_EQ(a.T_GB.y(), b.T_GB.y());
    ASSERT_NEAR(WrapAngle(a.T_GB.yaw() - b.T_GB.yaw()), 0.0, 1e-14) << a.T_GB.yaw();
  }
}

// evo's files: comments, tabs, several blanks, a quaternion not exactly normalised, z != 0.
TEST(Tum, ReadsEvoStyleLines) {
  const double h = 0.3;  // yaw 0.6
  const std::string text = "# timestamp tx ty tz qx qy qz qw\n\n1.0 0.5\t-0.25  0.7 0 0 " +
                           std::to_string(std::sin(h) * 1.0004) + " " +
                           std::to_string(std::cos(h) * 1.0004) + "\r\n2 1 2 0 0 0 -1 0\n";
  const Trajectory t = ParseTum(text, "traj.tum");
  ASSERT_EQ(t.points.size(), 2u);
  EXPECT_EQ(t.points[0].t, 1.0);
  EXPECT_EQ(t.points[0].T_GB.x(), 0.5);
  EXPECT_EQ(t.points[0].T_GB.y(), -0.25);
  EXPECT_NEAR(t.points[0].T_GB.yaw(), 0.6, 1e-5);  // std::to_string keeps 6 decimals
  EXPECT_NEAR(std::abs(t.points[1].T_GB.yaw()), kPi, 1e-15);  // q = -z: yaw pi
}

TEST(Tum, RejectsBadInput) {
  EXPECT_THAT(TumErrorOf(""), HasSubstr("traj.tum:1:1: expected at least one pose line"));
  EXPECT_THAT(TumErrorOf("# only a comment\n"), HasSubstr("traj.tum:2:1: expected at least one"));
  EXPECT_THAT(TumErrorOf("t,x,y,yaw\n0,0,0,0\n"),
              HasSubstr("traj.tum:1:10: expected 8 blank-separated numbers 't x y z qx qy qz qw' "
                        "(TUM), found 1"));
  EXPECT_THAT(TumErrorOf("0 0 0 0 0 0 0 1 9\n"), HasSubstr("traj.tum:1:17: expected 8"));
  EXPECT_THAT(TumErrorOf("0 0 abc 0 0 0 0 1\n"),
              HasSubstr("traj.tum:1:5: field 'y': expected a number, got 'abc'"));
  EXPECT_THAT(TumErrorOf("0 0 0 0 0 0 0 nan\n"), HasSubstr("traj.tum:1:15: field 'qw'"));
  EXPECT_THAT(TumErrorOf("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n"),
              HasSubstr("traj.tum:3:1: field 't': expected a time after the previous row's 1"));
  EXPECT_THAT(TumErrorOf("0 0 0 0 0 0 0 2\n"),
              HasSubstr("traj.tum:1:9: fields 'qx'..'qw': expected a unit quaternion"));
  EXPECT_THAT(TumErrorOf("0 0 0 0 0.1 0 0 0.995\n"),
              HasSubstr("traj.tum:1:9: fields 'qx'..'qw': expected a rotation about z"));
}

TEST(Tum, FormatByExtensionOrName) {
  EXPECT_EQ(TrajectoryFormatOf("a/smooth.tum", "auto"), TrajectoryFormat::kTum);
  EXPECT_EQ(TrajectoryFormatOf("a/SMOOTH.TUM", "auto"), TrajectoryFormat::kTum);
  EXPECT_EQ(TrajectoryFormatOf("a/smooth.csv", "auto"), TrajectoryFormat::kCsv);
  EXPECT_EQ(TrajectoryFormatOf("tum", "auto"), TrajectoryFormat::kCsv);
  EXPECT_EQ(TrajectoryFormatOf("a/smooth.txt", "tum"), TrajectoryFormat::kTum);
  EXPECT_EQ(TrajectoryFormatOf("a/smooth.tum", "csv"), TrajectoryFormat::kCsv);
  EXPECT_THROW(TrajectoryFormatOf("a.csv", "kitti"), InputError);
}

}  // namespace
}  // namespace ofsfuse::io
