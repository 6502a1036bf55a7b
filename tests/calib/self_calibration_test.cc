#include "calib/self_calibration.h"

#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::calib {
namespace {

constexpr double kDeg = kPi / 180.0;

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

TEST(SelfCalibration, Explore) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.seed = 1;
  config.duration_s = 60.0;
  config.drift = sim::Drift::kNone;
  config.camera_rate_hz = 1.0;
  const sim::SimRun run = sim::Simulate(config);
  const SelfCalibrationResult r = SelfCalibrate(PerturbedGuess(run.rig), run.ofs, run.camera);
  for (size_t i = 0; i < 3; ++i) {
    const OfsSensor& e = r.rig.sensors[i];
    const OfsSensor& t = run.rig.sensors[i];
    std::printf("s%zu k %.5f (%.5f) beta %.3f deg (sd %.3f) p err %.2f mm (sd %.2f %.2f) h %d mirrored cost %.4g\n",
                i, e.scale_m_per_count / t.scale_m_per_count - 1.0, r.sd[i](3) / t.scale_m_per_count,
                WrapAngle(e.mount_angle_rad - t.mount_angle_rad) / kDeg, r.sd[i](2) / kDeg,
                (e.p_B - t.p_B).norm() * 1e3, r.sd[i](0) * 1e3, r.sd[i](1) * 1e3, e.handedness,
                r.cost_mirrored[i]);
  }
  std::printf("cost %.6g chi2/dof %.3f cond %.3g\n", r.final_cost, r.chi2_per_dof,
              r.identifiability.condition);
  for (auto& w : r.warnings) std::printf("warn %s\n", w.c_str());
}

}  // namespace
}  // namespace ofsfuse::calib
