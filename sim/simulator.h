// Testbed simulator (DESIGN.md "sim/"): a body trajectory, OFS counts integrated from the exact
// sensor motion (not from the estimators' count model), lost counts, SQUAL, dropouts, and camera
// fixes with the thesis' noise (tab. 5.4).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::sim {

enum class Scenario {
  kPhase1,  // thesis slide tests (tabs. 5.2/5.3): steps, OFS 10 Hz, a camera fix at each step end
  kPhase2,  // air-bearing run: manual-like roto-translation, OFS 100 Hz, camera 0.2 Hz
};
enum class Drift { kLostCount, kAdditive, kScale, kNone };

Scenario ParseScenario(const std::string& s);  // "phase1" | "phase2"; InputError otherwise
Drift ParseDrift(const std::string& s);        // "lostcount" | "additive" | "scale" | "none"

struct Dropout {
  int sensor = 0;
  double t_start = 0.0, t_end = 0.0;  // s; readings in [t_start, t_end) are empty
};

struct SimConfig {
  Scenario scenario = Scenario::kPhase2;
  std::uint64_t seed = 1;
  double duration_s = 0.0;      // <= 0: the scenario's default (phase2: 120 s)
  double ofs_rate_hz = 0.0;     // <= 0: default (phase1 10 Hz, phase2 100 Hz)
  double camera_rate_hz = 0.0;  // <= 0: default (phase2 0.2 Hz; phase1 fixes at step ends)
  Drift drift = Drift::kLostCount;
  double camera_outlier_fraction = 0.0;  // fraction of fixes replaced by gross outliers
  std::vector<Dropout> dropouts;
};

struct SimRun {
  Rig rig;                          // the true rig (written as rig.yaml)
  OfsLog ofs;
  std::vector<CameraFix> camera;    // with covariance (diagonal, the configured sigmas)
  Trajectory truth;                 // at every OFS epoch, with body velocity
};

SimRun Simulate(const SimConfig& config);

}  // namespace ofsfuse::sim
