#include "pipeline/drift_summary.h"

#include <gtest/gtest.h>

#include <cmath>

#include "sim/simulator.h"

namespace ofsfuse::pipeline {
namespace {

BiasSample Scale(double t, int sensor, double sx, double sy, double sd) {
  BiasSample b;
  b.t = t;
  b.sensor = sensor;
  b.has_scale = true;
  b.s = Eigen::Vector2d(sx, sy);
  b.has_sd = true;
  b.sd = Eigen::Vector4d(0, 0, sd, 2 * sd);
  return b;
}

TEST(BiasStats, HandComputed) {
  Rig rig;
  rig.sensors.resize(2);
  rig.sensors[0].name = "left";
  rig.sensors[1].name = "right";
  // sensor 0 sx: -0.02, 0.00, 0.05 -> mean 0.01, population sd sqrt((9+1+16)/3)*0.01.
  const std::vector<BiasSample> bias = {Scale(0, 0, -0.02, 0.1, 0.01), Scale(0, 1, 0.3, 0.3, 0.5),
                                        Scale(1, 0, 0.00, 0.1, 0.02),
                                        Scale(2, 0, 0.05, 0.1, 0.03)};
  const std::vector<BiasFieldStats> s = BiasStats(bias, rig);
  ASSERT_EQ(s.size(), 4u);  // (0, sx), (0, sy), (1, sx), (1, sy): no additive fields
  EXPECT_EQ(s[0].sensor_name, "left");
  EXPECT_EQ(s[0].field, "sx");
  EXPECT_EQ(s[0].nodes, 3);
  EXPECT_NEAR(s[0].mean, 0.01, 1e-15);
  EXPECT_NEAR(s[0].sd, 0.01 * std::sqrt(26.0 / 3.0), 1e-15);
  EXPECT_DOUBLE_EQ(s[0].min, -0.02);
  EXPECT_DOUBLE_EQ(s[0].max, 0.05);
  EXPECT_DOUBLE_EQ(s[0].first, -0.02);
  EXPECT_DOUBLE_EQ(s[0].last, 0.05);
  EXPECT_NEAR(s[0].mean_posterior_sd, 0.02, 1e-15);
  EXPECT_EQ(s[1].field, "sy");
  EXPECT_NEAR(s[1].sd, 0.0, 1e-15);
  EXPECT_NEAR(s[1].mean_posterior_sd, 0.04, 1e-15);
  EXPECT_EQ(s[2].sensor_name, "right");
  EXPECT_EQ(s[2].nodes, 1);
}

TEST(SummarizeResets, HandComputed) {
  std::vector<baseline::BiasReset> r(3);
  r[0].t = 0.0;
  r[0].bias = Eigen::Vector3d(0.0, 0.0, 0.0);  // the start: no drift yet
  r[1].t = 5.0;
  r[1].bias = Eigen::Vector3d(0.03, 0.04, -0.1);  // 5 cm in 5 s
  r[2].t = 15.0;
  r[2].bias = Eigen::Vector3d(0.01, 0.0, 0.2);  // 1 cm in 10 s
  const ResetStats s = SummarizeResets(r);
  EXPECT_EQ(s.resets, 3);
  EXPECT_NEAR(s.mean_xy_m, 0.06 / 3, 1e-15);
  EXPECT_NEAR(s.max_xy_m, 0.05, 1e-15);
  EXPECT_NEAR(s.max_yaw_rad, 0.2, 1e-15);
  EXPECT_NEAR(s.mean_yaw_rad, 0.1, 1e-15);
  EXPECT_NEAR(s.mean_rate_xy_m_per_s, (0.05 / 5 + 0.01 / 10) / 2, 1e-15);
  EXPECT_NEAR(s.mean_rate_yaw_rad_per_s, (0.1 / 5 + 0.2 / 10) / 2, 1e-15);
  EXPECT_TRUE(std::isnan(SummarizeResets({}).mean_rate_xy_m_per_s));
}

TEST(CheckOfsLog, FindsTheSimulatedDropout) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.duration_s = 12.0;
  c.seed = 4;
  c.dropouts.push_back({1, 5.0, 6.0});
  const sim::SimRun run = sim::Simulate(c);
  const OfsHealth h = CheckOfsLog(run.ofs, 0.2);
  ASSERT_EQ(h.dropouts.size(), 1u);
  const Dropout& d = h.dropouts[0];
  EXPECT_EQ(d.sensor, 1);
  // Readings in [5, 6) are empty: at 100 Hz the epochs 5.00 .. 5.99 (100 of them).
  EXPECT_NEAR(d.t_start, 5.0, 0.011);
  EXPECT_NEAR(d.t_end, 5.99, 0.011);
  EXPECT_NEAR(d.epochs, 100, 1);
  EXPECT_EQ(h.missing[1], d.epochs);
  EXPECT_EQ(h.missing[0], 0);
  EXPECT_EQ(h.missing[2], 0);
  // A threshold longer than the gap reports nothing.
  EXPECT_TRUE(CheckOfsLog(run.ofs, 1.5).dropouts.empty());
}

TEST(CheckOfsLog, CountsSaturatedRegisters) {
  OfsLog log;
  log.num_sensors = 1;
  for (int k = 0; k < 5; ++k) {
    OfsEpoch e;
    e.t = 0.01 * k;
    OfsReading r;
    r.valid = true;
    r.dx = k == 2 ? 127 : (k == 0 ? -128 : 3);  // the first epoch's counts are ignored
    r.dy = k == 3 ? -128 : -4;
    e.readings.push_back(r);
    log.epochs.push_back(e);
  }
  const OfsHealth h = CheckOfsLog(log);
  EXPECT_EQ(h.saturated[0], 2);
  EXPECT_TRUE(h.dropouts.empty());
}

}  // namespace
}  // namespace ofsfuse::pipeline
