#include "research/progress.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include <fmt/core.h>

namespace ofsfuse::research {
namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace

StudyProgress::StudyProgress(std::ostream* out) : out_(out), t0_(Now()) {}

void StudyProgress::Plan(int n, const std::string& stage) {
  if (n < 0) {  // solves planned that will not run (a grid walk stopped early)
    planned_ = std::max(done_, planned_ + n);
    return;
  }
  int& reserve = reserved_[stage];
  const int from_reserve = std::min(n, reserve);
  reserve -= from_reserve;
  planned_ += n - from_reserve;
}

void StudyProgress::Reserve(const std::string& stage, int n) {
  reserved_[stage] += std::max(n, 0);
  planned_ += std::max(n, 0);
}

void StudyProgress::Done(int n) {
  done_ += n;
  planned_ = std::max(planned_, done_);  // a solve nobody planned still counts
}

double StudyProgress::elapsed_s() const { return Now() - t0_; }

double StudyProgress::left_s() const {
  if (done_ <= 0) return std::numeric_limits<double>::quiet_NaN();
  return elapsed_s() / done_ * (planned_ - done_);
}

std::string FormatDuration(double s) {
  if (!std::isfinite(s)) return "?";
  s = std::max(0.0, s);
  if (s < 60.0) return fmt::format("{:.0f} s", s);
  const long total = std::lround(s);
  if (total < 3600) return fmt::format("{} min {:02d} s", total / 60, static_cast<int>(total % 60));
  return fmt::format("{} h {:02d} min", total / 3600, static_cast<int>((total % 3600) / 60));
}

std::string StudyProgress::Status() const {
  const int pct = planned_ > 0 ? static_cast<int>(100.0 * done_ / planned_) : 0;
  std::string s = fmt::format("[{}/{} solves, {} %, {} elapsed", done_, planned_, pct,
                              FormatDuration(elapsed_s()));
  if (done_ > 0 && planned_ > done_) s += ", about " + FormatDuration(left_s()) + " left";
  return s + "]";
}

void StudyProgress::Line(const std::string& text) const {
  if (out_ != nullptr) *out_ << "drift: " << text << ' ' << Status() << '\n' << std::flush;
}

}  // namespace ofsfuse::research
