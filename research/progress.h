// Overall progress of a drift study (issue 18 item 4): solves done of solves planned, the wall
// time so far and an estimate of the time left (mean time per solve so far x solves left), for
// the progress lines on stderr of `ofsfuse drift`. Values only; no thread safety (one study runs
// its solves one after the other).
#pragma once

#include <map>
#include <ostream>
#include <string>

namespace ofsfuse::research {

class StudyProgress {
 public:
  // out: where Line() writes (nullptr: nowhere; the counting still works).
  explicit StudyProgress(std::ostream* out);

  // Adds n solves of `stage` to the plan (n < 0: removes planned solves that will not run).
  // Solves reserved for the same stage are used first (a later stage counted early plans its
  // solves again when it starts: they are not counted twice).
  void Plan(int n, const std::string& stage = "");
  // Counts n solves of a later stage now, so that the time left covers it from the start.
  void Reserve(const std::string& stage, int n);
  void Done(int n = 1);

  int planned() const { return planned_; }
  int done() const { return done_; }
  double elapsed_s() const;
  // Seconds left: elapsed / done x (planned - done); NaN before the first solve.
  double left_s() const;
  // "[37/212 solves, 17 %, 1 min 05 s elapsed, about 5 min 08 s left]".
  std::string Status() const;
  // Writes "drift: TEXT STATUS\n" to out (when set).
  void Line(const std::string& text) const;
  std::ostream* out() const { return out_; }

 private:
  std::ostream* out_;
  double t0_;
  int planned_ = 0, done_ = 0;
  std::map<std::string, int> reserved_;
};

// "42 s", "3 min 05 s", "1 h 02 min".
std::string FormatDuration(double seconds);

}  // namespace ofsfuse::research
