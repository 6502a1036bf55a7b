// Latency percentiles in fixed memory (a live run is unbounded): log-spaced bins, 50 per
// decade from 100 ns to 100 s (a percentile is the upper edge of its bin, within 4.7 %), and
// the exact maximum. Used by `ofsfuse online` and the live detector.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

namespace ofsfuse::pipeline {

class LatencyHistogram {
 public:
  void Add(double s) {
    ++n_;
    max_ = std::max(max_, s);
    const double x = std::log10(std::max(s, kMin) / kMin) * kPerDecade;
    ++bins_[std::min(static_cast<size_t>(x), bins_.size() - 1)];
  }
  double Percentile(double q) const {  // s
    if (n_ == 0) return 0.0;
    if (q >= 1.0) return max_;
    const double target = std::ceil(q * static_cast<double>(n_));
    double acc = 0.0;
    for (size_t i = 0; i < bins_.size(); ++i) {
      acc += static_cast<double>(bins_[i]);
      if (acc >= target) return std::min(max_, kMin * std::pow(10.0, (i + 1) / kPerDecade));
    }
    return max_;
  }
  long count() const { return n_; }

 private:
  static constexpr double kMin = 1e-7, kPerDecade = 50.0;
  std::array<long, 450> bins_{};
  long n_ = 0;
  double max_ = 0.0;
};

}  // namespace ofsfuse::pipeline
