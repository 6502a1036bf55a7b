#include "eval/drift_maneuver.h"

#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "sim/simulator.h"

namespace ofsfuse::eval {
namespace {

TEST(DriftManeuver, StudentTQuantileMatchesTables) {
  EXPECT_NEAR(StudentTQuantile(0.975, 1), 12.7062, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 2), 4.3027, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 3), 3.1824, 5e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 5), 2.5706, 1e-3);
  EXPECT_NEAR(StudentTQuantile(0.975, 10), 2.2281, 1e-4);
  EXPECT_NEAR(StudentTQuantile(0.975, 100), 1.9840, 1e-4);
}

// The fraction of epochs labelled `want` among those of [t0, t1].
double Fraction(const Trajectory& tr, const std::vector<MotionClass>& labels, double t0,
                double t1, MotionClass want) {
  int n = 0, ok = 0;
  for (size_t k = 0; k < tr.points.size(); ++k) {
    if (tr.points[k].t < t0 || tr.points[k].t > t1) continue;
    ++n;
    ok += labels[k] == want;
  }
  return n > 0 ? double(ok) / n : 1.0;
}

// Truth of a phase1 run (the slide steps of thesis tabs. 5.2/5.3): the middle 60 % of every step
// is its class (translation along a body axis, or rotation about B's origin), the pauses still.
// The min-jerk ends of a step are slower than the thresholds, hence the margins.
TEST(DriftManeuver, SegmentsPhase1TruthSteps) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase1;
  const sim::SimRun run = sim::Simulate(c);
  ASSERT_GE(run.motions.size(), 4u);
  const std::vector<MotionClass> labels = ClassifyMotion(run.truth);
  int translations = 0, rotations = 0;
  for (size_t s = 0; s < run.motions.size(); ++s) {
    const sim::SlideMotion& m = run.motions[s];
    const bool rot = std::abs(m.delta.yaw()) > 1e-9;
    rotations += rot;
    translations += !rot;
    const double len = m.t_end - m.t_start;
    EXPECT_GE(Fraction(run.truth, labels, m.t_start + 0.2 * len, m.t_end - 0.2 * len,
                       rot ? MotionClass::kRotation : MotionClass::kTranslation),
              0.95)
        << "step " << s;
    const double next = s + 1 < run.motions.size() ? run.motions[s + 1].t_start
                                                   : run.truth.points.back().t;
    EXPECT_GE(Fraction(run.truth, labels, m.t_end + 0.5, next - 0.5, MotionClass::kStill), 0.95)
        << "pause after step " << s;
  }
  EXPECT_GT(translations, 0);
  EXPECT_GT(rotations, 0);
}

// A constant lost fraction f (lost-count model reduced to its base term: no speed or yaw
// dependence, no susceptibility, asymmetry or bursts) against the true trajectory: the measured
// loss fraction of every sensor in every moving class is within 10 % of f, its 95 % CI is
// narrower than f / 2, and the CIs cover f in all but at most one of the (sensor, class) cells
// (6 cells here: P(two or more misses) ~ 3 % for honest intervals). The per-reading loss
// u ~ Gamma(2, 1/2) makes the loss noisy; its mean is f.
TEST(DriftManeuver, RecoversAConstantLossFraction) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.duration_s = 60.0;
  c.ofs_rate_hz = 50.0;
  c.drift = sim::Drift::kLostCount;
  const double f = 0.05;
  c.lost = sim::LostCountParams{};
  c.lost.base = f;
  c.lost.per_speed = c.lost.per_yaw_rate = c.lost.per_speed_yaw_rate = 0.0;
  c.lost.susceptibility_sd = 0.0;
  c.lost.direction_asymmetry_sd = 0.0;
  c.lost.burst_rate_per_m = c.lost.burst_rate_per_rad = 0.0;
  const sim::SimRun run = sim::Simulate(c);
  const std::vector<MotionClass> labels = ClassifyMotion(run.truth);
  const std::vector<ClassDrift> d = DriftByClass(run.rig, run.ofs, run.truth, labels, {});
  ASSERT_EQ(d.size(), run.rig.sensors.size() * kNumMotionClasses);
  int checked = 0, missed = 0;
  for (const ClassDrift& cd : d) {
    if (cd.label == MotionClass::kStill || std::isnan(cd.loss_fraction.value)) continue;
    if (cd.travel_m < 0.1) continue;
    std::printf("sensor %d %-16s travel %.2f m: loss %.4f [%.4f, %.4f] (%d clusters)\n",
                cd.sensor, ToString(cd.label).c_str(), cd.travel_m, cd.loss_fraction.value,
                cd.loss_fraction.lo, cd.loss_fraction.hi, cd.loss_fraction.clusters);
    EXPECT_NEAR(cd.loss_fraction.value, f, 0.1 * f);
    missed += !(cd.loss_fraction.lo <= f && f <= cd.loss_fraction.hi);
    EXPECT_LT(cd.loss_fraction.hi - cd.loss_fraction.lo, f / 2);
    // counts per metre = fraction / scale.
    EXPECT_NEAR(cd.loss_per_m.value * run.rig.sensors[cd.sensor].scale_m_per_count,
                cd.loss_fraction.value, 1e-12);
    ++checked;
  }
  EXPECT_GE(checked, 3);
  EXPECT_LE(missed, 1);
}

// The realised loss of a simulated run per sensor per class, from the simulator's drift truth
// (SimRun::exact_counts, drifted_counts): counts lost along the exact motion per metre of sensor
// travel, sum (exact - drifted) . exact / |exact| / sum k |exact|, over the readings of the
// class (labels of `labels`).
std::vector<double> RealisedLossPerM(const sim::SimRun& run, const std::vector<MotionClass>& labels,
                                     int sensor) {
  std::vector<double> lost(kNumMotionClasses, 0.0), travel(kNumMotionClasses, 0.0);
  const double k_m = run.rig.sensors[sensor].scale_m_per_count;
  for (size_t k = 1; k < run.ofs.epochs.size(); ++k) {
    if (!run.ofs.epochs[k].readings[sensor].valid) continue;
    const Eigen::Vector2d& c = run.exact_counts[k][sensor];
    const double cn = c.norm();
    if (cn < 1e-12) continue;
    const int cls = static_cast<int>(labels[k]);
    lost[cls] += (c - run.drifted_counts[k][sensor]).dot(c) / cn;
    travel[cls] += k_m * cn;
  }
  std::vector<double> r(kNumMotionClasses);
  for (int c = 0; c < kNumMotionClasses; ++c) r[c] = travel[c] > 0 ? lost[c] / travel[c] : NAN;
  return r;
}

// The full lost-count model (speed- and turn-dependent loss, susceptibility, direction asymmetry,
// bursts) at the default strength and at strength 3, against the true trajectory: the loss per
// metre of every (sensor, moving class) cell with 0.2 m of travel or more equals the simulator's
// realised loss within 3 % (the constant-twist prediction per reading against the exactly
// integrated motion) plus 5 counts over the cell's travel (the sub-count remainder, +-0.5 count
// per axis, at each of the class's entries and exits). The 95 % CI is about the loss process,
// of which the run is one realisation: it must contain the realised loss too. Seeds 1-3.
TEST(DriftManeuver, LossPerMetreMatchesTheSimulatedTruth) {
  for (double strength : {1.0, 3.0}) {
    int cells = 0;
    for (std::uint64_t seed : {1, 2, 3}) {
      sim::SimConfig c;
      c.scenario = sim::Scenario::kPhase2;
      c.seed = seed;
      c.duration_s = 60.0;
      c.ofs_rate_hz = 50.0;
      c.drift = sim::Drift::kLostCount;
      c.drift_strength = strength;
      const sim::SimRun run = sim::Simulate(c);
      const std::vector<MotionClass> labels = ClassifyMotion(run.truth);
      const std::vector<ClassDrift> d = DriftByClass(run.rig, run.ofs, run.truth, labels, {});
      for (const ClassDrift& cd : d) {
        if (cd.label == MotionClass::kStill || std::isnan(cd.loss_per_m.value)) continue;
        if (cd.travel_m < 0.2) continue;
        const double truth = RealisedLossPerM(run, labels, cd.sensor)[static_cast<int>(cd.label)];
        std::printf("strength %.0f seed %d sensor %d %-16s travel %.2f m: loss %.2f [%.2f, %.2f] "
                    "counts/m, realised %.2f\n",
                    strength, int(seed), cd.sensor, ToString(cd.label).c_str(), cd.travel_m,
                    cd.loss_per_m.value, cd.loss_per_m.lo, cd.loss_per_m.hi, truth);
        EXPECT_NEAR(cd.loss_per_m.value, truth, 0.03 * std::abs(truth) + 5.0 / cd.travel_m);
        EXPECT_LE(cd.loss_per_m.lo, truth);
        EXPECT_GE(cd.loss_per_m.hi, truth);
        ++cells;
      }
    }
    EXPECT_GE(cells, 6);
  }
}

}  // namespace
}  // namespace ofsfuse::eval
