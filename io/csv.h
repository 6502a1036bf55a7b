// Low-level helpers shared by the CSV readers and writers of io/: line and field splitting that
// remembers where each field starts (for "FILE:LINE:COLUMN:" messages), strict number parsing
// with std::from_chars, and shortest round-trip number formatting with std::to_chars.
// Internal to io/ but kept in a header so that the live mode and fuzzers can reuse the pieces.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace ofsfuse::io::csv {

// One comma-separated field, with surrounding blanks (space, tab) trimmed.
struct Field {
  std::string_view text;
  int column = 1;  // 1-based character column of text's first character in the line
};

// Strips a trailing '\r' (CRLF files) from a line that has no '\n'.
std::string_view StripCr(std::string_view line);
bool IsBlank(std::string_view line);

// Splits a line (no '\n') into fields; an empty line gives one empty field. Reuses *fields.
void SplitFields(std::string_view line, std::vector<Field>* fields);

// A data row of exactly num_columns fields (as many as the header): strips a trailing '\r' from
// *line, splits it into *fields, and throws InputError naming the line and the column where the
// row is short or long (an empty line is an error too).
void SplitRow(const std::string& name, int line_no, int num_columns, std::string_view* line,
              std::vector<Field>* fields);

// Throws InputError("NAME:LINE:COLUMN: WHAT, got " + Echo(GOT)).
[[noreturn]] void Fail(const std::string& name, int line, int column, const std::string& what,
                       std::string_view got);

// Text from an input as a message shows it: in single quotes, NUL and other control bytes
// escaped (\0, \t, \r, \n, \xNN; bytes >= 0x80 kept, for UTF-8), and a text longer than
// kEchoMaxChars cut to its first kEchoMaxChars characters: "'abc...' (10485760 characters)".
// A 10 MB malformed line gives a message of about 250 bytes, not 10 MB on stderr.
constexpr size_t kEchoMaxChars = 200;
std::string Echo(std::string_view text);

// Finite double (a leading '+' is accepted; "nan", "inf", hex and trailing text are not).
// field_name is used in the message ("field 'x': expected a number, got 'abc'").
double ParseDouble(const std::string& name, int line, const Field& f, std::string_view field_name);
// Integer within +-2^53 (exact as a double); what_int names it in the message ("an integer count").
int64_t ParseInt(const std::string& name, int line, const Field& f, std::string_view field_name,
                 const char* what_int = "an integer");

// Same checks on a bare string; return false instead of throwing.
bool ToDouble(std::string_view s, double* v);  // finite only
bool ToInt(std::string_view s, int64_t* v);

// Shortest text that reads back bitwise equal (std::to_chars); "-0" for -0.0.
// Throws std::invalid_argument for NaN/inf: no file format here admits them.
void AppendDouble(std::string* out, double v);
std::string FormatDouble(double v);
void AppendInt(std::string* out, int64_t v);

// Iterates the lines of a whole text: numbers them from 1, strips '\r', and reports blank lines
// at the end of the text as the end (a blank line followed by more data is returned, so the
// caller rejects it).
class LineReader {
 public:
  explicit LineReader(std::string_view text);
  // False at the end of the text (or when only blank lines remain).
  bool Next(std::string_view* line, int* line_no);

 private:
  std::string_view text_;
  size_t pos_ = 0;
  int line_no_ = 0;
};

// Header of a CSV file: names and columns, with duplicate names rejected.
struct Header {
  std::vector<Field> fields;
  int Find(std::string_view name) const;  // index, -1 when absent
};
// Parses line 1 (a UTF-8 BOM is skipped). Throws on an empty header or a duplicate column.
Header ParseHeader(std::string_view line, const std::string& name, int line_no);

}  // namespace ofsfuse::io::csv
