#include "calib/motions_csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/error.h"

namespace ofsfuse::calib {
namespace {

using ::testing::HasSubstr;

std::string ErrorOf(const std::string& text) {
  try {
    ParseMotionsCsv(text, "m.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(MotionsCsv, ParsesAnyColumnOrderAndRoundTrips) {
  const auto steps = ParseMotionsCsv("dyaw,t_start,t_end,dx,dy\n0.5,1,2,0.1,-0.2\n0,3,4.5,0,0\n",
                                     "m.csv");
  ASSERT_EQ(steps.size(), 2u);
  EXPECT_EQ(steps[0].t_start, 1.0);
  EXPECT_EQ(steps[0].t_end, 2.0);
  EXPECT_EQ(steps[0].delta.x(), 0.1);
  EXPECT_EQ(steps[0].delta.y(), -0.2);
  EXPECT_EQ(steps[0].delta.yaw(), 0.5);
  const auto again = ParseMotionsCsv(FormatMotionsCsv(steps), "m2.csv");
  ASSERT_EQ(again.size(), 2u);
  EXPECT_EQ(again[1].t_end, 4.5);
  EXPECT_EQ(again[0].delta.yaw(), 0.5);
}

TEST(MotionsCsv, ErrorsNameFileLineColumn) {
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy\n1,2,0,0\n"), HasSubstr("m.csv:1:1: missing column 'dyaw'"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw,foo\n"), HasSubstr("m.csv:1:26: unknown column 'foo'"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n1,2,abc,0,0\n"),
              HasSubstr("m.csv:2:5: field 'dx': expected a finite number, got 'abc'"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n1,2,0,nan,0\n"), HasSubstr("m.csv:2:7:"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n2,1,0,0,0\n"),
              HasSubstr("m.csv:2:3: t_end must be after t_start"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n1,3,0,0,0\n2,4,0,0,0\n"),
              HasSubstr("m.csv:3:1: step overlaps the previous one"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n1,3,0,0\n"), HasSubstr("m.csv:2:"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n"), HasSubstr("no steps"));
  EXPECT_THAT(ErrorOf(""), HasSubstr("m.csv:1:1: empty file"));
  EXPECT_THAT(ErrorOf("t_start,t_end,dx,dy,dyaw\n1,2,0,0,0\n\n3,4,0,0,0\n"),
              HasSubstr("m.csv:3:1: blank line"));
}

}  // namespace
}  // namespace ofsfuse::calib
