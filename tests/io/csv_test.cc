// csv::Echo and the messages that echo input text (issue 17): a long malformed line is cut to
// 200 characters with its length stated, NUL and control bytes are shown escaped.
#include "io/csv.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "core/error.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

std::string MessageOf(const std::string& text) {
  try {
    ParseOfsCsv(text, "ofs.csv");
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(CsvEcho, ShortTextIsQuotedUnchanged) {
  EXPECT_EQ(csv::Echo("abc"), "'abc'");
  EXPECT_EQ(csv::Echo(""), "''");
  EXPECT_EQ(csv::Echo("1e3,\xc3\xa9"), "'1e3,\xc3\xa9'");  // UTF-8 kept
}

TEST(CsvEcho, NulAndControlBytesAreEscaped) {
  EXPECT_EQ(csv::Echo(std::string("a\0b", 3)), "'a\\0b'");
  EXPECT_EQ(csv::Echo("a\tb\rc\nd\x1b"
                      "e\x7f"),
            "'a\\tb\\rc\\nd\\x1be\\x7f'");
}

TEST(CsvEcho, LongTextIsCutTo200CharactersWithItsLength) {
  const std::string text(10'000'000, 'x');
  const std::string echo = csv::Echo(text);
  EXPECT_EQ(echo, "'" + std::string(csv::kEchoMaxChars, 'x') + "...' (10000000 characters)");
  // Exactly at the limit: not cut.
  EXPECT_EQ(csv::Echo(std::string(200, 'y')), "'" + std::string(200, 'y') + "'");
}

TEST(CsvEcho, ACutDoesNotSplitAUtf8Sequence) {
  const std::string text = std::string(199, 'x') + "\xc3\xa9" + std::string(50, 'z');
  EXPECT_EQ(csv::Echo(text), "'" + std::string(199, 'x') + "...' (251 characters)");
}

// Issue 17, item 7: a 10 MB malformed line was echoed whole to stderr.
TEST(CsvEcho, A10MegabyteMalformedLineGivesAShortMessageWithTheLocation) {
  const std::string line = "0.02,1," + std::string(10'000'000, '7') + "x";
  const std::string msg = MessageOf("t,dx0,dy0\n0.01,0,0\n" + line + "\n");
  EXPECT_LT(msg.size(), 400u) << msg.substr(0, 400);
  EXPECT_THAT(msg, HasSubstr("ofs.csv:3:8: "));
  EXPECT_THAT(msg, HasSubstr("(10000001 characters)"));
}

TEST(CsvEcho, ANulByteInAFieldIsShownEscaped) {
  const std::string msg = MessageOf(std::string("t,dx0,dy0\n0.01,0,0\n0.02,1\0,2\n", 29));
  EXPECT_THAT(msg, HasSubstr("ofs.csv:3:6: "));
  EXPECT_THAT(msg, HasSubstr("got '1\\0'"));
  EXPECT_THAT(msg, Not(HasSubstr(std::string(1, '\0'))));
}

}  // namespace
}  // namespace ofsfuse::io
