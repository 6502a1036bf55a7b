// bias.csv reader/writer: empty fields for unused bias models, sd columns, exact round trips.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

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
    ParseBiasCsv(text, "bias.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

TEST(BiasCsv, ParsesModelsAndStandardDeviations) {
  const auto s = ParseBiasCsv(
      "t,sensor,bx,by,sx,sy,sd_bx,sd_by,sd_sx,sd_sy\n"
      "0,0,1.5,-2,,,0.1,0.2,,\n"
      "0,1,,,0.01,-0.02,,,0.001,0.002\n"
      "1,0,3,4,0.5,0.25,,,,\n",
      "bias.csv");
  ASSERT_EQ(s.size(), 3u);
  EXPECT_TRUE(s[0].has_additive);
  EXPECT_FALSE(s[0].has_scale);
  EXPECT_TRUE(s[0].has_sd);
  EXPECT_EQ(s[0].b, Eigen::Vector2d(1.5, -2));
  EXPECT_EQ(s[0].sd, Eigen::Vector4d(0.1, 0.2, 0, 0));
  EXPECT_EQ(s[1].sensor, 1);
  EXPECT_FALSE(s[1].has_additive);
  EXPECT_EQ(s[1].s, Eigen::Vector2d(0.01, -0.02));
  EXPECT_EQ(s[1].sd, Eigen::Vector4d(0, 0, 0.001, 0.002));
  EXPECT_TRUE(s[2].has_additive && s[2].has_scale);
  EXPECT_FALSE(s[2].has_sd);  // all four sd fields empty
  EXPECT_EQ(s[2].t, 1.0);
  EXPECT_TRUE(ParseBiasCsv("t,sensor,bx,by,sx,sy\n", "b").empty());
}

TEST(BiasCsv, RejectsBadInput) {
  EXPECT_THAT(ErrorOf(""), HasSubstr("bias.csv:1:1: expected a header line"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx\n"), HasSubstr("bias.csv:1:18: header: missing column "
                                                        "'sy'"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy,sd_bx\n"),
              HasSubstr("bias.csv:1:22: header: expected all four sd columns or none"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy,bz\n"),
              HasSubstr("bias.csv:1:22: header: unknown column"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy\n0,0,1,,,\n"),
              HasSubstr("bias.csv:2:7: field 'by': expected a number because 'bx' has one"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy\n0,-1,1,2,,\n"),
              HasSubstr("bias.csv:2:3: field 'sensor': expected a sensor index >= 0, got '-1'"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy\n0,0.5,1,2,,\n"),
              HasSubstr("bias.csv:2:3: field 'sensor': expected a sensor index >= 0, got '0.5'"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy\n0,0,1,2,nan,1\n"),
              HasSubstr("bias.csv:2:9: field 'sx': expected a finite number, got 'nan'"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy\n0,0,1,2,,\n0,1,1,2\n"),
              HasSubstr("bias.csv:3:8: expected 6 fields as in the header, found 4"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy,sd_bx,sd_by,sd_sx,sd_sy\n0,0,1,2,,,0.1,0.1,0.1,\n"),
              HasSubstr("bias.csv:2:19: field 'sd_sx': expected empty because 'sx' is empty"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy,sd_bx,sd_by,sd_sx,sd_sy\n0,0,1,2,,,0.1,,,\n"),
              HasSubstr("bias.csv:2:15: field 'sd_by': expected a standard deviation because"));
  EXPECT_THAT(ErrorOf("t,sensor,bx,by,sx,sy,sd_bx,sd_by,sd_sx,sd_sy\n0,0,1,2,,,0.1,-1,,\n"),
              HasSubstr("bias.csv:2:15: field 'sd_by': expected a standard deviation >= 0"));
}

std::vector<BiasSample> RandomSamples(std::mt19937* rng, int n, bool with_sd) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<BiasSample> v;
  for (int k = 0; k < n; ++k) {
    BiasSample s;
    s.t = 0.5 * (k / 3);
    s.sensor = k % 3;
    s.has_additive = k % 4 != 1;
    s.has_scale = k % 4 != 0;
    if (s.has_additive) s.b = Eigen::Vector2d(10 * u(*rng), 10 * u(*rng));
    if (s.has_scale) s.s = Eigen::Vector2d(0.05 * u(*rng), 0.05 * u(*rng));
    s.has_sd = with_sd;
    if (with_sd) {
      if (s.has_additive) s.sd.head<2>() = Eigen::Vector2d(1 + u(*rng), 1 + u(*rng));
      if (s.has_scale) s.sd.tail<2>() = Eigen::Vector2d(0.01 + 0.01 * u(*rng), 0.02);
    }
    v.push_back(s);
  }
  return v;
}

TEST(BiasCsv, WriteReadRoundTripIsExact) {
  const fs::path dir = TempDir();
  const std::string path = (dir / "bias.csv").string();
  for (bool with_sd : {false, true}) {
    std::mt19937 rng(with_sd ? 1 : 2);
    const auto samples = RandomSamples(&rng, 900, with_sd);
    WriteBiasCsv(path, samples);
    const auto back = ReadBiasCsv(path);
    ASSERT_EQ(back.size(), samples.size());
    for (size_t k = 0; k < samples.size(); ++k) {
      ASSERT_EQ(back[k].t, samples[k].t);
      ASSERT_EQ(back[k].sensor, samples[k].sensor);
      ASSERT_EQ(back[k].has_additive, samples[k].has_additive);
      ASSERT_EQ(back[k].has_scale, samples[k].has_scale);
      ASSERT_EQ(back[k].has_sd, samples[k].has_sd);
      ASSERT_EQ(back[k].b, samples[k].b);
      ASSERT_EQ(back[k].s, samples[k].s);
      ASSERT_EQ(back[k].sd, samples[k].sd);
    }
  }
  // Unused model fields are empty in the file.
  std::vector<BiasSample> one(1);
  one[0].has_scale = true;
  one[0].s = Eigen::Vector2d(0.25, -0.5);
  WriteBiasCsv(path, one);
  EXPECT_EQ(ReadFile(path), "t,sensor,bx,by,sx,sy\n0,0,,,0.25,-0.5\n");
  fs::remove_all(dir);
}

TEST(BiasCsv, CheckRunAcceptsWhatTheWriterWrites) {
  if (!CheckRunAvailable()) GTEST_SKIP() << "no /usr/bin/python3 or " << CheckRunScript();
  const fs::path dir = TempDir();
  std::mt19937 rng(4);
  const fs::path path = dir / "bias.csv";
  WriteBiasCsv(path.string(), RandomSamples(&rng, 60, true));
  EXPECT_EQ(CheckRun("bias", path), 0) << "see " << path << ".check";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::io
