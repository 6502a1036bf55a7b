#include "calib/slide_calibration.h"

#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "sim/simulator.h"

namespace ofsfuse::calib {
namespace {

constexpr double kDeg = kPi / 180.0;

std::vector<SlideStep> ToSteps(const std::vector<sim::SlideMotion>& motions) {
  std::vector<SlideStep> steps;
  for (const sim::SlideMotion& m : motions) steps.push_back({m.t_start, m.t_end, m.delta});
  return steps;
}

// A rough guess: every position 2 cm off, mount angles 5 deg off, scales 5 % off.
Rig PerturbedGuess(const Rig& truth) {
  Rig g = truth;
  for (size_t i = 0; i < g.sensors.size(); ++i) {
    OfsSensor& s = g.sensors[i];
    s.p_B += Eigen::Vector2d(0.02, -0.02);
    s.mount_angle_rad = WrapAngle(s.mount_angle_rad + 5.0 * kDeg);
    s.scale_m_per_count *= 1.05;
    s.handedness = +1;
  }
  return g;
}

struct Errors {
  double k_rel = 0.0, beta = 0.0, pos = 0.0;
};
Errors ErrorsOf(const OfsSensor& est, const OfsSensor& truth) {
  return {std::abs(est.scale_m_per_count / truth.scale_m_per_count - 1.0),
          std::abs(WrapAngle(est.mount_angle_rad - truth.mount_angle_rad)),
          (est.p_B - truth.p_B).norm()};
}

TEST(SlideCalibration, Explore) {
  for (int seed = 1; seed <= 5; ++seed) {
    for (sim::Drift drift : {sim::Drift::kNone, sim::Drift::kLostCount}) {
      sim::SimConfig config;
      config.scenario = sim::Scenario::kPhase1;
      config.seed = seed;
      config.drift = drift;
      const sim::SimRun run = sim::Simulate(config);
      const SlideCalibrationResult r =
          CalibrateSlides(PerturbedGuess(run.rig), run.ofs, ToSteps(run.motions));
      for (size_t i = 0; i < 3; ++i) {
        const Errors c = ErrorsOf(r.closed_form.sensors[i], run.rig.sensors[i]);
        const Errors f = ErrorsOf(r.refined.sensors[i], run.rig.sensors[i]);
        std::printf("seed %d drift %d s%zu cf k %.5f b %.4f p %.5f | ref k %.5f b %.4f p %.5f | sd k %.5f b %.4f px %.5f py %.5f rms %.3f other/cost %.1f\n",
                    seed, int(drift), i, c.k_rel, c.beta / kDeg, c.pos, f.k_rel, f.beta / kDeg,
                    f.pos, r.fits[i].sd(3) / run.rig.sensors[i].scale_m_per_count,
                    r.fits[i].sd(2) / kDeg, r.fits[i].sd(0), r.fits[i].sd(1), r.fits[i].rms_counts,
                    r.fits[i].cost_other / r.fits[i].cost);
      }
      for (auto& w : r.warnings) std::printf("  warn: %s\n", w.c_str());
      if (seed == 1) std::printf("%s", FormatRigTable(r.refined, r.fits, "refined").c_str());
    }
  }
}

}  // namespace
}  // namespace ofsfuse::calib
