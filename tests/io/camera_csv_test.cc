// camera.csv reader/writer: yaw wrapping, covariance columns (all six or none, positive
// definite), FILE:LINE:COLUMN messages, exact round trips, check_run.py as outside reader.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>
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
    ParseCameraCsv(text, "c.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

const char* kCovHeader = "t,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw\n";

TEST(CameraCsv, ParsesPosesAndWrapsYaw) {
  const auto fixes = ParseCameraCsv(
      "t,x,y,yaw\n0.5,1,-2,4.0\n1.0,0,0,-3.141592653589793\n"
      "1.5,0,0,-20\n",
      "c.csv");
  ASSERT_EQ(fixes.size(), 3u);
  EXPECT_FALSE(fixes[0].has_cov);
  EXPECT_EQ(fixes[0].T_GB.x(), 1.0);
  EXPECT_EQ(fixes[0].T_GB.y(), -2.0);
  EXPECT_NEAR(fixes[0].T_GB.yaw(), 4.0 - 2 * kPi, 1e-15);
  EXPECT_DOUBLE_EQ(fixes[1].T_GB.yaw(), kPi);  // -pi maps to +pi: the range is (-pi, pi]
  EXPECT_NEAR(fixes[2].T_GB.yaw(), -20 + 6 * kPi, 1e-14);
}

TEST(CameraCsv, ParsesCovarianceInAnyColumnOrder) {
  const auto fixes = ParseCameraCsv(
      "t,var_yaw,x,cov_yyaw,y,var_y,yaw,cov_xyaw,cov_xy,var_x\n"
      "0.1,9,1,0.2,2,4,0.3,0.1,0.5,1\n",
      "c.csv");
  ASSERT_EQ(fixes.size(), 1u);
  ASSERT_TRUE(fixes[0].has_cov);
  Cov3 want;
  want << 1, 0.5, 0.1, 0.5, 4, 0.2, 0.1, 0.2, 9;
  EXPECT_EQ(fixes[0].cov, want);
  EXPECT_EQ(fixes[0].T_GB.yaw(), 0.3);
}

TEST(CameraCsv, HeaderOnlyIsAnEmptyListButAnEmptyFileIsAnError) {
  EXPECT_TRUE(ParseCameraCsv("t,x,y,yaw\r\n", "c.csv").empty());
  EXPECT_THAT(ErrorOf(""), HasSubstr("c.csv:1:1: expected a header line"));
}

TEST(CameraCsv, RejectsBadHeaders) {
  EXPECT_THAT(ErrorOf("t,x,y,yaw,vx\n"),
              HasSubstr("c.csv:1:11: header: unknown column; expected t,x,y,yaw"));
  EXPECT_THAT(ErrorOf("t,x,y\n"), HasSubstr("c.csv:1:6: header: missing column 'yaw'"));
  EXPECT_THAT(ErrorOf("x,t,y,yaw\n"), HasSubstr("c.csv:1:1: header: expected 't' as the first"));
  // Five of the six covariance columns: the error points at the first one present.
  EXPECT_THAT(ErrorOf("t,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw\n"),
              HasSubstr("c.csv:1:11: header: expected all six covariance columns or none, "
                        "missing 'var_yaw', got 'var_x'"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw,var_yaw\n"), HasSubstr("c.csv:1:11: header: expected all six"));
}

TEST(CameraCsv, RejectsCovarianceThatIsNotPositiveDefinite) {
  // Line 3: correlation 1.2 between x and y.
  const std::string msg =
      ErrorOf(std::string(kCovHeader) + "0.1,0,0,0,1,0,0,1,0,1\n" + "0.2,0,0,0,1,1.2,0,1,0,1\n");
  EXPECT_THAT(msg, HasSubstr("c.csv:3:11: fields 'var_x'..'var_yaw': expected a positive "
                             "definite covariance"));
  EXPECT_THAT(msg, HasSubstr("got '1,1.2,0,1,0,1'"));
  EXPECT_THAT(ErrorOf(std::string(kCovHeader) + "0.1,0,0,0,-1,0,0,1,0,1\n"),
              HasSubstr("c.csv:2:11:"));
  EXPECT_THAT(ErrorOf(std::string(kCovHeader) + "0.1,0,0,0,1,0,0,1,0,0\n"),
              HasSubstr("c.csv:2:11:"));
}

TEST(CameraCsv, RejectsNonNumbersNanFieldCountAndTime) {
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n0.1,1,2,nan\n"),
              HasSubstr("c.csv:2:9: field 'yaw': expected a finite number, got 'nan'"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n0.1,1,two,0\n"),
              HasSubstr("c.csv:2:7: field 'y': expected a number, got 'two'"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n0.1,1,2\n"),
              HasSubstr("c.csv:2:8: expected 4 fields as in the header, found 3"));
  EXPECT_THAT(ErrorOf("t,x,y,yaw\n0.1,1,2,3\n0.05,1,2,3\n"),
              HasSubstr("c.csv:3:1: field 't': expected a time after the previous row's 0.1"));
  EXPECT_THAT(ErrorOf(std::string(kCovHeader) + "0.1,0,0,0,1,0,0,1,0,inf\n"),
              HasSubstr("c.csv:2:21: field 'var_yaw': expected a finite number"));
}

std::vector<CameraFix> RandomFixes(std::mt19937* rng, int n, bool with_cov) {
  std::uniform_real_distribution<double> u(-1.0, 1.0), dt(1e-3, 5.0);
  std::vector<CameraFix> fixes;
  double t = dt(*rng);
  for (int k = 0; k < n; ++k) {
    CameraFix f;
    f.t = t;
    t += dt(*rng);
    f.T_GB = SE2d(3 * u(*rng), 3 * u(*rng), 10 * u(*rng));
    f.has_cov = with_cov;
    if (with_cov) {
      Eigen::Matrix3d L = Eigen::Matrix3d::Zero();
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j <= i; ++j) L(i, j) = 1e-3 * u(*rng);
        L(i, i) = 1e-3 * (1.5 + u(*rng));
      }
      f.cov = L * L.transpose();
    }
    fixes.push_back(f);
  }
  return fixes;
}

TEST(CameraCsv, WriteReadRoundTripIsExact) {
  const fs::path dir = TempDir();
  const std::string path = (dir / "camera.csv").string();
  for (bool with_cov : {false, true}) {
    std::mt19937 rng(with_cov ? 11 : 12);
    const auto fixes = RandomFixes(&rng, 1500, with_cov);
    WriteCameraCsv(path, fixes);
    const auto back = ReadCameraCsv(path);
    ASSERT_EQ(back.size(), fixes.size());
    for (size_t k = 0; k < fixes.size(); ++k) {
      ASSERT_EQ(back[k].t, fixes[k].t);
      ASSERT_EQ(back[k].T_GB.x(), fixes[k].T_GB.x());
      ASSERT_EQ(back[k].T_GB.y(), fixes[k].T_GB.y());
      ASSERT_EQ(back[k].T_GB.yaw(), fixes[k].T_GB.yaw());
      ASSERT_EQ(back[k].has_cov, with_cov);
      if (with_cov) {
        // The file holds the upper triangle: the symmetric matrix comes back bitwise equal.
        ASSERT_EQ(back[k].cov, fixes[k].cov) << k;
      }
    }
  }
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(CameraCsv, WriterDropsCovarianceColumnsUnlessEveryFixHasOne) {
  const fs::path dir = TempDir();
  std::mt19937 rng(3);
  auto fixes = RandomFixes(&rng, 5, true);
  fixes[2].has_cov = false;
  const std::string path = (dir / "camera.csv").string();
  WriteCameraCsv(path, fixes);
  EXPECT_EQ(ReadFile(path).substr(0, 10), "t,x,y,yaw\n");
  EXPECT_FALSE(ReadCameraCsv(path)[0].has_cov);
  fs::remove_all(dir);
}

TEST(CameraCsv, RowFormatterAndStreamingParserAgree) {
  std::mt19937 rng(5);
  const auto fixes = RandomFixes(&rng, 20, true);
  PoseCsvParser p("udp", /*allow_velocity=*/false);
  p.ParseHeader(CameraCsvHeader(true), 1);
  ASSERT_TRUE(p.has_cov());
  for (size_t k = 0; k < fixes.size(); ++k) {
    const CameraFix f = ToCameraFix(p.ParseRow(FormatCameraRow(fixes[k], true), 2 + k), true);
    ASSERT_EQ(f.t, fixes[k].t);
    ASSERT_EQ(f.T_GB.yaw(), fixes[k].T_GB.yaw());
    ASSERT_EQ(f.cov, fixes[k].cov);
  }
}

TEST(CameraCsv, CheckRunAcceptsWhatTheWriterWrites) {
  if (!CheckRunAvailable()) GTEST_SKIP() << "no /usr/bin/python3 or " << CheckRunScript();
  const fs::path dir = TempDir();
  for (bool with_cov : {false, true}) {
    std::mt19937 rng(21);
    const fs::path path = dir / "camera.csv";
    WriteCameraCsv(path.string(), RandomFixes(&rng, 100, with_cov));
    EXPECT_EQ(CheckRun("camera", path), 0) << "see " << path << ".check";
  }
  fs::remove_all(dir);
}


// Regression (see TrajectoryCsv.HugeYawIsWrappedExactlyAndRoundTrips): the same parser reads
// camera rows, so a huge yaw must come out in (-pi, pi] here too.
TEST(CameraCsv, HugeYawIsWrappedIntoRange) {
  const auto fixes = ParseCameraCsv("t,x,y,yaw\n0,1,2,1e300\n1,1,2,-4.4870391548227901e213\n",
                                    "c.csv");
  ASSERT_EQ(fixes.size(), 2u);
  EXPECT_EQ(fixes[0].T_GB.yaw(), std::remainder(1e300, 2 * kPi));
  EXPECT_EQ(fixes[1].T_GB.yaw(), std::remainder(-4.4870391548227901e213, 2 * kPi));
  for (const CameraFix& f : fixes) {
    EXPECT_GT(f.T_GB.yaw(), -kPi);
    EXPECT_LE(f.T_GB.yaw(), kPi);
  }
}

}  // namespace
}  // namespace ofsfuse::io
