#include "calib/slide_calibration.h"

#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "core/error.h"
#include "sim/simulator.h"

namespace ofsfuse::calib {
namespace {

constexpr double kDeg = kPi / 180.0;

std::vector<SlideStep> ToSteps(const std::vector<sim::SlideMotion>& motions) {
  std::vector<SlideStep> steps;
  for (const sim::SlideMotion& m : motions) steps.push_back({m.t_start, m.t_end, m.delta});
  return steps;
}

// A rough guess: every position 2 cm off, mount angles 5 deg off, scales 5 % off, all right-
// handed.
Rig PerturbedGuess(const Rig& truth) {
  Rig g = truth;
  for (OfsSensor& s : g.sensors) {
    s.p_B += Eigen::Vector2d(0.02, -0.02);
    s.mount_angle_rad = WrapAngle(s.mount_angle_rad + 5.0 * kDeg);
    s.scale_m_per_count *= 1.05;
    s.handedness = +1;
  }
  return g;
}

struct Errors {
  double k_rel = 0.0, beta_rad = 0.0, pos_m = 0.0;
};
Errors ErrorsOf(const OfsSensor& est, const OfsSensor& truth) {
  return {est.scale_m_per_count / truth.scale_m_per_count - 1.0,
          std::abs(WrapAngle(est.mount_angle_rad - truth.mount_angle_rad)),
          (est.p_B - truth.p_B).norm()};
}

sim::SimRun Phase1(int seed, sim::Drift drift, int left_handed = -1) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase1;
  config.seed = seed;
  config.drift = drift;
  config.left_handed_sensor = left_handed;
  return sim::Simulate(config);
}

// Quantisation only (Drift::kNone): the chip keeps its remainder, so a step's summed counts are
// off by the difference of two remainders in [-0.5, 0.5] per axis (sd 0.41 counts). Sensor 0
// moves 3080 counts in the 11 translation steps: sd of k (relative) and of beta 0.41 sqrt(11) /
// 3080 = 4.4e-4 -> tolerances 0.2 % and 0.08 deg (> 3 sd). Positions come from the two 4-deg
// rotations (36 counts each): sd per axis 0.29 counts * k / theta = 2.1 mm -> 6.5 mm (3 sd of a
// 2-D error).
TEST(SlideCalibration, RecoversRigFromQuantisedCounts) {
  const sim::SimRun run = Phase1(1, sim::Drift::kNone);
  const SlideCalibrationResult r =
      CalibrateSlides(PerturbedGuess(run.rig), run.ofs, ToSteps(run.motions));
  ASSERT_EQ(r.fits.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    for (const Rig* rig : {&r.closed_form, &r.refined}) {
      const Errors e = ErrorsOf(rig->sensors[i], run.rig.sensors[i]);
      EXPECT_LT(std::abs(e.k_rel), 0.002) << i;
      EXPECT_LT(e.beta_rad, 0.08 * kDeg) << i;
      EXPECT_LT(e.pos_m, 0.0065) << i;
      EXPECT_EQ(rig->sensors[i].handedness, 1);
    }
    // Refinement fits the counts to quantisation level (sd 0.41, bounded by 1).
    EXPECT_LT(r.fits[i].rms_counts, 0.6) << i;
    EXPECT_EQ(r.fits[i].steps_used, 13);
  }
  std::printf("%s", FormatRigTable(r.refined, r.fits, "refined, drift none").c_str());
}

// Lost counts (the simulator's default drift): counts are only ever lost, so the fitted scale is
// the effective one, larger than the true k by the mean loss fraction (base 0.2 % + speed term,
// times a log-normal susceptibility of sd 0.5, plus bursts: up to ~3 %). Positions rest on two
// 4-deg rotations of 36 counts where a burst loses ~2 counts (13 mm at k/theta = 7 mm/count):
// 20 mm. Over 5 seeds the refinement, which fits every step, is on average at least as close as
// the closed form in scale and mount angle (it uses all 13 steps for both).
TEST(SlideCalibration, LostCountsSeveralSeeds) {
  double cf_k = 0.0, ref_k = 0.0, cf_b = 0.0, ref_b = 0.0;
  for (int seed = 1; seed <= 5; ++seed) {
    const sim::SimRun run = Phase1(seed, sim::Drift::kLostCount);
    const SlideCalibrationResult r =
        CalibrateSlides(PerturbedGuess(run.rig), run.ofs, ToSteps(run.motions));
    for (size_t i = 0; i < 3; ++i) {
      const Errors c = ErrorsOf(r.closed_form.sensors[i], run.rig.sensors[i]);
      const Errors f = ErrorsOf(r.refined.sensors[i], run.rig.sensors[i]);
      EXPECT_GT(f.k_rel, -0.002) << "seed " << seed << " sensor " << i;  // lost, never gained
      EXPECT_LT(f.k_rel, 0.03) << "seed " << seed << " sensor " << i;
      EXPECT_LT(f.beta_rad, 0.5 * kDeg) << "seed " << seed << " sensor " << i;
      EXPECT_LT(f.pos_m, 0.020) << "seed " << seed << " sensor " << i;
      EXPECT_LT(c.pos_m, 0.020) << "seed " << seed << " sensor " << i;
      EXPECT_EQ(r.refined.sensors[i].handedness, 1);
      // A mirrored sensor fits these steps far worse.
      EXPECT_GT(r.fits[i].cost_other, 100.0 * r.fits[i].cost);
      cf_k += std::abs(c.k_rel);
      ref_k += std::abs(f.k_rel);
      cf_b += c.beta_rad;
      ref_b += f.beta_rad;
      std::printf("seed %d %s: cf k %+.4f%% beta %.4f deg p %.2f mm | ref k %+.4f%% beta %.4f deg "
                  "p %.2f mm (sd k %.4f%% beta %.4f deg px %.2f py %.2f mm)\n",
                  seed, run.rig.sensors[i].name.c_str(), 100 * c.k_rel, c.beta_rad / kDeg,
                  1e3 * c.pos_m, 100 * f.k_rel, f.beta_rad / kDeg, 1e3 * f.pos_m,
                  100 * r.fits[i].sd(3) / run.rig.sensors[i].scale_m_per_count,
                  r.fits[i].sd(2) / kDeg, 1e3 * r.fits[i].sd(0), 1e3 * r.fits[i].sd(1));
    }
  }
  std::printf("mean |k err| cf %.4f%% ref %.4f%%, mean beta err cf %.4f ref %.4f deg\n",
              100 * cf_k / 15, 100 * ref_k / 15, cf_b / 15 / kDeg, ref_b / 15 / kDeg);
  EXPECT_LE(ref_b, cf_b * 1.05);
  EXPECT_LE(ref_k, cf_k * 1.05);
}

TEST(SlideCalibration, WrongHandednessInGuessIsCorrected) {
  const sim::SimRun run = Phase1(2, sim::Drift::kLostCount, /*left_handed=*/1);
  ASSERT_EQ(run.rig.sensors[1].handedness, -1);
  const SlideCalibrationResult r =
      CalibrateSlides(PerturbedGuess(run.rig), run.ofs, ToSteps(run.motions));
  EXPECT_EQ(r.closed_form.sensors[1].handedness, -1);
  EXPECT_EQ(r.refined.sensors[1].handedness, -1);
  EXPECT_EQ(r.refined.sensors[0].handedness, 1);
  EXPECT_EQ(r.refined.sensors[2].handedness, 1);
  const Errors e = ErrorsOf(r.refined.sensors[1], run.rig.sensors[1]);
  EXPECT_LT(std::abs(e.k_rel), 0.03);
  EXPECT_LT(e.beta_rad, 0.5 * kDeg);
  EXPECT_LT(e.pos_m, 0.020);
  bool warned = false;
  for (const std::string& w : r.warnings) warned |= w.find("ofs1: handedness corrected") == 0;
  EXPECT_TRUE(warned);
}

// Translations only: positions do not enter the counts (theta = 0), so the information of
// (px, py) is exactly zero: a warning names them and they stay at the guess; k and beta are
// still recovered to the quantisation tolerances.
TEST(SlideCalibration, TranslationOnlyWarnsPositionsUnobservable) {
  const sim::SimRun run = Phase1(1, sim::Drift::kNone);
  std::vector<SlideStep> steps;
  for (const SlideStep& s : ToSteps(run.motions)) {
    if (s.delta.yaw() == 0.0) steps.push_back(s);
  }
  ASSERT_EQ(steps.size(), 11u);
  const Rig guess = PerturbedGuess(run.rig);
  const SlideCalibrationResult r = CalibrateSlides(guess, run.ofs, steps);
  for (size_t i = 0; i < 3; ++i) {
    const std::string& name = guess.sensors[i].name;
    bool warned_px = false, warned_py = false, warned_other = false;
    for (const std::string& w : r.warnings) {
      if (w.find("not identifiable") == std::string::npos) continue;
      warned_px |= w.find(name + ".px") != std::string::npos;
      warned_py |= w.find(name + ".py") != std::string::npos;
      warned_other |= w.find(name + ".scale") != std::string::npos ||
                      w.find(name + ".mount_angle") != std::string::npos;
    }
    EXPECT_TRUE(warned_px && warned_py) << name << ": " << ::testing::PrintToString(r.warnings);
    EXPECT_FALSE(warned_other);
    EXPECT_EQ(r.refined.sensors[i].p_B, guess.sensors[i].p_B);
    EXPECT_TRUE(std::isnan(r.fits[i].sd(0)));
    const Errors e = ErrorsOf(r.refined.sensors[i], run.rig.sensors[i]);
    EXPECT_LT(std::abs(e.k_rel), 0.002);
    EXPECT_LT(e.beta_rad, 0.08 * kDeg);
  }
}

TEST(SlideCalibration, SensorCountMismatchIsInputError) {
  const sim::SimRun run = Phase1(1, sim::Drift::kNone);
  Rig guess = run.rig;
  guess.sensors.pop_back();
  EXPECT_THROW(CalibrateSlides(guess, run.ofs, ToSteps(run.motions)), InputError);
}

}  // namespace
}  // namespace ofsfuse::calib
