// ofs.csv reader/writer: every rejection names FILE:LINE:COLUMN, round trips are exact, and the
// independent checker (shared/tools/check_run.py) accepts what the writer writes.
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

std::string ErrorOf(const std::string& text, int expected_sensors = -1) {
  try {
    ParseOfsCsv(text, "f.csv", expected_sensors);
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

TEST(OfsCsv, ParsesValuesSqualAndMissingReadings) {
  const OfsLog log = ParseOfsCsv(
      "t,dx0,dy0,squal0,dx1,dy1,squal1\n"
      "0.01,0,0,40,1,-2,50\n"
      "0.02,-128,127,,,,0\n",
      "f.csv", 2);
  ASSERT_EQ(log.num_sensors, 2);
  EXPECT_TRUE(log.has_squal);
  ASSERT_EQ(log.epochs.size(), 2u);
  EXPECT_EQ(log.epochs[0].t, 0.01);
  EXPECT_TRUE(log.epochs[0].readings[1].valid);
  EXPECT_EQ(log.epochs[0].readings[1].dx, 1.0);
  EXPECT_EQ(log.epochs[0].readings[1].dy, -2.0);
  EXPECT_EQ(log.epochs[0].readings[1].squal, 50);
  EXPECT_EQ(log.epochs[1].readings[0].dx, -128.0);
  EXPECT_EQ(log.epochs[1].readings[0].dy, 127.0);
  EXPECT_EQ(log.epochs[1].readings[0].squal, -1);  // empty squal field
  EXPECT_FALSE(log.epochs[1].readings[1].valid);   // empty dx and dy: no reading
  EXPECT_EQ(log.epochs[1].readings[1].squal, 0);
}

TEST(OfsCsv, AnyColumnOrderAfterTBrightnessIgnoredSqualPerSensor) {
  const OfsLog log = ParseOfsCsv("t,dy1,br0,dx0,squal1,dy0,dx1\n1.5,7,99.5,3,200,4,6\n", "f.csv");
  ASSERT_EQ(log.num_sensors, 2);
  EXPECT_TRUE(log.has_squal);
  const OfsEpoch& e = log.epochs[0];
  EXPECT_EQ(e.readings[0].dx, 3.0);
  EXPECT_EQ(e.readings[0].dy, 4.0);
  EXPECT_EQ(e.readings[0].squal, -1);  // sensor 0 has no squal column
  EXPECT_EQ(e.readings[1].dx, 6.0);
  EXPECT_EQ(e.readings[1].dy, 7.0);
  EXPECT_EQ(e.readings[1].squal, 200);
}

TEST(OfsCsv, ToleratesCrlfTrailingBlankLinesAndBlanksAroundFields) {
  const OfsLog log =
      ParseOfsCsv("t, dx0 ,dy0\r\n0.1, 3 ,\t-4\r\n0.2,5,6\r\n\r\n  \n\n", "f.csv", 1);
  ASSERT_EQ(log.epochs.size(), 2u);
  EXPECT_EQ(log.epochs[0].readings[0].dx, 3.0);
  EXPECT_EQ(log.epochs[0].readings[0].dy, -4.0);
  EXPECT_EQ(log.epochs[1].t, 0.2);
  EXPECT_FALSE(log.has_squal);
  // No final newline at all is fine too.
  EXPECT_EQ(ParseOfsCsv("t,dx0,dy0\n0.1,1,2", "f.csv").epochs.size(), 1u);
}

TEST(OfsCsv, RejectsEmptyFileAndHeaderOnly) {
  EXPECT_THAT(ErrorOf(""), HasSubstr("f.csv:1:1: expected a header line"));
  EXPECT_THAT(ErrorOf("\n\n"), HasSubstr("f.csv:1:1:"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n"), HasSubstr("f.csv:2:1: expected at least one data row"));
}

TEST(OfsCsv, RejectsBadHeaders) {
  EXPECT_THAT(ErrorOf("x,dx0,dy0\n0,1,2\n"),
              HasSubstr("f.csv:1:1: header: expected 't' as the first column, got 'x'"));
  // dx1 (column 11) without dy1.
  EXPECT_THAT(ErrorOf("t,dx0,dy0,dx1\n0,1,2,3\n"),
              HasSubstr("f.csv:1:11: header: missing column 'dy1'"));
  // Sensor 1 missing entirely while sensor 2 exists: not contiguous.
  EXPECT_THAT(ErrorOf("t,dx0,dy0,dx2,dy2\n0,1,2,3,4\n"),
              HasSubstr("f.csv:1:11: header: missing column 'dx1'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0,foo\n0,1,2,3\n"),
              HasSubstr("f.csv:1:11: header: unknown column; expected t, dx<i>, dy<i>, "
                        "squal<i> or br<i>, got 'foo'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0,dx01\n0,1,2,3\n"), HasSubstr("f.csv:1:11: header: unknown"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0,dx0\n0,1,2,3\n"),
              HasSubstr("f.csv:1:11: header: expected each column once"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0,squal1\n0,1,2,3\n"),
              HasSubstr("f.csv:1:11: header: column of sensor 1 but no dx1,dy1"));
  EXPECT_THAT(ErrorOf("t\n0\n"), HasSubstr("f.csv:1:1: header: expected columns dx0,dy0"));
  EXPECT_THAT(ErrorOf("t,dx0,,dy0\n0,1,2,3\n"),
              HasSubstr("f.csv:1:7: header: expected a column name"));
}

TEST(OfsCsv, RejectsSensorCountThatDiffersFromRig) {
  const std::string msg = ErrorOf("t,dx0,dy0,dx1,dy1\n0,1,2,3,4\n", 3);
  EXPECT_THAT(msg, HasSubstr("f.csv:1:1: header: expected 3 sensors (as in the rig), found 2"));
  EXPECT_THAT(msg, HasSubstr("got 't,dx0,dy0,dx1,dy1'"));
  EXPECT_NO_THROW(ParseOfsCsv("t,dx0,dy0,dx1,dy1\n0,1,2,3,4\n", "f.csv", 2));
}

TEST(OfsCsv, RejectsNonNumbersAndNonFinite) {
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,2\nabc,1,2\n"),
              HasSubstr("f.csv:3:1: field 't': expected a number, got 'abc'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\nnan,1,2\n"),
              HasSubstr("f.csv:2:1: field 't': expected a finite number, got 'nan'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\ninf,1,2\n"),
              HasSubstr("f.csv:2:1: field 't': expected a finite number, got 'inf'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n-infinity,1,2\n"), HasSubstr("f.csv:2:1: field 't'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n1e400,1,2\n"),
              HasSubstr("f.csv:2:1: field 't': expected a finite number, got '1e400'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0x10,1,2\n"), HasSubstr("f.csv:2:1: field 't'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1s,1,2\n"), HasSubstr("f.csv:2:1: field 't'"));
  // Brightness is ignored but must still be a number.
  EXPECT_THAT(ErrorOf("t,dx0,dy0,br0\n0.1,1,2,inf\n"),
              HasSubstr("f.csv:2:9: field 'br0': expected a finite number, got 'inf'"));
}

TEST(OfsCsv, RejectsNonIntegerCounts) {
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,3.5,2\n"),
              HasSubstr("f.csv:2:5: field 'dx0': expected an integer count, got '3.5'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,3,2e1\n"),
              HasSubstr("f.csv:2:7: field 'dy0': expected an integer count, got '2e1'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,nan,2\n"),
              HasSubstr("f.csv:2:5: field 'dx0': expected an integer count, got 'nan'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,99999999999999999999\n"),
              HasSubstr("f.csv:2:7: field 'dy0': expected an integer count"));
  // Whitespace is trimmed, and the column points at the field's first character.
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,   x,2\n"),
              HasSubstr("f.csv:2:8: field 'dx0': expected an integer count, got 'x'"));
}

TEST(OfsCsv, RejectsOneOfDxDyEmpty) {
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,,2\n"),
              HasSubstr("f.csv:2:5: field 'dx0': expected an integer count because 'dy0' has one"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,\n"), HasSubstr("f.csv:2:7: field 'dy0'"));
}

TEST(OfsCsv, RejectsSqualOutOfRange) {
  EXPECT_THAT(ErrorOf("t,dx0,dy0,squal0\n0.1,1,2,256\n"),
              HasSubstr("f.csv:2:9: field 'squal0': expected an integer 0..255, got '256'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0,squal0\n0.1,1,2,-1\n"), HasSubstr("f.csv:2:9: field 'squal0'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0,squal0\n0.1,1,2,7.5\n"), HasSubstr("f.csv:2:9: field 'squal0'"));
}

TEST(OfsCsv, RejectsWrongNumberOfFields) {
  // Too few: the column is just past the end of the line.
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1\n"),
              HasSubstr("f.csv:2:6: expected 3 fields as in the header, found 2, got '0.1,1'"));
  // Too many: the column of the first extra field.
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,2,33\n"),
              HasSubstr("f.csv:2:9: expected 3 fields as in the header, found 4"));
  // A blank line followed by more data is not a tolerated trailing blank line.
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,2\n\n0.2,1,2\n"),
              HasSubstr("f.csv:3:1: expected a data row of 3 fields, found an empty line"));
}

TEST(OfsCsv, RejectsNonIncreasingTime) {
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,2\n0.1,1,2\n"),
              HasSubstr("f.csv:3:1: field 't': expected a time after the previous row's 0.1 "
                        "(strictly increasing), got '0.1'"));
  EXPECT_THAT(ErrorOf("t,dx0,dy0\n0.1,1,2\n0.2,1,2\n0.15,1,2\n"), HasSubstr("f.csv:4:1:"));
}

TEST(OfsCsv, StreamingParserMatchesWholeFileAndSurvivesABadRow) {
  OfsCsvParser p("live", 2);
  EXPECT_THROW(p.ParseRow("0.1,1,2,3,4", 2), std::logic_error);
  p.ParseHeader("t,dx0,dy0,dx1,dy1\r", 1);
  EXPECT_TRUE(p.has_header());
  EXPECT_EQ(p.num_sensors(), 2);
  const OfsEpoch a = p.ParseRow("0.1,1,2,3,4\r", 2);
  EXPECT_EQ(a.readings[1].dy, 4.0);
  try {
    p.ParseRow("0.2,1,2,3.5,4", 3);
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("live:3:9: field 'dx1'"));
  }
  // The rejected row did not advance the clock: 0.15 > 0.1 is still accepted.
  const OfsEpoch b = p.ParseRow("0.15,,,5,6", 4);
  EXPECT_FALSE(b.readings[0].valid);
  EXPECT_EQ(b.readings[1].dx, 5.0);
  EXPECT_THROW(p.ParseRow("0.15,1,1,1,1", 5), InputError);
}

OfsLog RandomLog(std::mt19937* rng, int n_sensors, int n_epochs, bool squal) {
  std::uniform_int_distribution<int> count(-300, 300), q(-1, 255), drop(0, 9);
  std::uniform_real_distribution<double> dt(1e-4, 0.05);
  OfsLog log;
  log.num_sensors = n_sensors;
  log.has_squal = squal;
  double t = -3.0 + dt(*rng);  // negative times are allowed: any clock
  for (int k = 0; k < n_epochs; ++k) {
    OfsEpoch e;
    e.t = t;
    t += dt(*rng);
    for (int i = 0; i < n_sensors; ++i) {
      OfsReading r;
      r.valid = drop(*rng) != 0;
      if (r.valid) {
        r.dx = count(*rng);
        r.dy = count(*rng);
      }
      r.squal = squal ? q(*rng) : -1;
      e.readings.push_back(r);
    }
    log.epochs.push_back(e);
  }
  return log;
}

void ExpectSameLog(const OfsLog& a, const OfsLog& b) {
  ASSERT_EQ(a.num_sensors, b.num_sensors);
  ASSERT_EQ(a.has_squal, b.has_squal);
  ASSERT_EQ(a.epochs.size(), b.epochs.size());
  for (size_t k = 0; k < a.epochs.size(); ++k) {
    ASSERT_EQ(a.epochs[k].t, b.epochs[k].t) << "epoch " << k;  // bitwise equal doubles
    for (int i = 0; i < a.num_sensors; ++i) {
      const OfsReading &ra = a.epochs[k].readings[i], &rb = b.epochs[k].readings[i];
      ASSERT_EQ(ra.valid, rb.valid);
      ASSERT_EQ(ra.dx, rb.dx);
      ASSERT_EQ(ra.dy, rb.dy);
      ASSERT_EQ(ra.squal, rb.squal);
    }
  }
}

TEST(OfsCsv, WriteReadRoundTripIsExact) {
  const fs::path dir = TempDir();
  for (int seed = 0; seed < 4; ++seed) {
    std::mt19937 rng(seed);
    const OfsLog log = RandomLog(&rng, 1 + seed % 3, 3000, seed % 2 == 0);
    const std::string path = (dir / "ofs.csv").string();
    WriteOfsCsv(path, log);
    ExpectSameLog(log, ReadOfsCsv(path, log.num_sensors));
    EXPECT_FALSE(fs::exists(path + ".tmp"));
  }
  fs::remove_all(dir);
}

TEST(OfsCsv, FormatRowAndHeaderMatchTheWriter) {
  EXPECT_EQ(OfsCsvHeader(2, true), "t,dx0,dy0,squal0,dx1,dy1,squal1");
  EXPECT_EQ(OfsCsvHeader(1, false), "t,dx0,dy0");
  OfsEpoch e;
  e.t = 0.125;
  e.readings.resize(2);
  e.readings[0] = {true, -3.0, 4.0, 17};
  e.readings[1] = {false, 0.0, 0.0, -1};
  EXPECT_EQ(FormatOfsRow(e, true), "0.125,-3,4,17,,,");
  EXPECT_EQ(FormatOfsRow(e, false), "0.125,-3,4,,");
}

TEST(OfsCsv, WriterRejectsNonIntegerCountsAndLeavesNoFile) {
  const fs::path dir = TempDir();
  OfsLog log;
  log.num_sensors = 1;
  log.epochs.resize(1);
  log.epochs[0].readings.push_back({true, 1.5, 2.0, -1});
  const std::string path = (dir / "ofs.csv").string();
  EXPECT_THROW(WriteOfsCsv(path, log), std::invalid_argument);
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(OfsCsv, CheckRunAcceptsWhatTheWriterWrites) {
  if (!CheckRunAvailable()) GTEST_SKIP() << "no /usr/bin/python3 or " << CheckRunScript();
  const fs::path dir = TempDir();
  std::mt19937 rng(7);
  for (bool squal : {false, true}) {
    const OfsLog log = RandomLog(&rng, 3, 200, squal);
    const fs::path path = dir / "ofs.csv";
    WriteOfsCsv(path.string(), log);
    EXPECT_EQ(CheckRun("ofs", path), 0) << "see " << path << ".check";
  }
  // And the checker is not a rubber stamp: it rejects a non-integer count too.
  WriteFileAtomic((dir / "bad.csv").string(), "t,dx0,dy0\n0.1,1.5,2\n");
  EXPECT_NE(CheckRun("ofs", dir / "bad.csv"), 0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::io
