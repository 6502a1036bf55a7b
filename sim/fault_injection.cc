#include "sim/fault_injection.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <utility>

#include "core/error.h"

namespace ofsfuse::sim {
namespace {

constexpr double kDeg = kPi / 180.0;

void CheckSensors(const Fault& f, const SimRun& run) {
  if (f.sensors.empty()) throw InputError("fault '" + f.name + "': no sensors given");
  for (int i : f.sensors)
    if (i < 0 || i >= run.ofs.num_sensors)
      throw InputError("fault '" + f.name + "': sensor " + std::to_string(i) + " outside the rig");
}

void CheckInterval(const Fault& f) {
  if (!(f.t_end > f.t_start)) throw InputError("fault '" + f.name + "': empty interval");
}

bool Inside(const Fault& f, double t) { return t >= f.t_start && t < f.t_end; }

// n distinct indices out of [lo, hi), sorted.
std::vector<int> Pick(int n, int lo, int hi, std::uint64_t seed) {
  std::vector<int> all(std::max(0, hi - lo));
  std::iota(all.begin(), all.end(), lo);
  std::mt19937_64 rng(seed);
  std::shuffle(all.begin(), all.end(), rng);
  all.resize(std::min<size_t>(all.size(), static_cast<size_t>(std::max(0, n))));
  std::sort(all.begin(), all.end());
  return all;
}

}  // namespace

Fault MakeFault(std::string name, FaultKind kind, std::vector<int> sensors, double t_start,
                double t_end) {
  Fault f;
  f.name = std::move(name);
  f.kind = kind;
  f.sensors = std::move(sensors);
  f.t_start = t_start;
  f.t_end = t_end;
  return f;
}

FaultEffect ApplyFault(const Fault& f, SimRun* run) {
  FaultEffect eff;
  if (run->camera_outlier.size() != run->camera.size())
    run->camera_outlier.assign(run->camera.size(), false);
  if (run->camera_truth.size() != run->camera.size()) run->camera_truth.clear();
  switch (f.kind) {
    case FaultKind::kNone:
      break;
    case FaultKind::kDropSensors:
    case FaultKind::kSqualZero:
    case FaultKind::kSaturation: {
      CheckSensors(f, *run);
      CheckInterval(f);
      if (f.kind == FaultKind::kSqualZero) run->ofs.has_squal = true;
      for (size_t k = 1; k < run->ofs.epochs.size(); ++k) {
        OfsEpoch& e = run->ofs.epochs[k];
        if (!Inside(f, e.t)) continue;
        for (int i : f.sensors) {
          OfsReading& r = e.readings[i];
          if (f.kind == FaultKind::kDropSensors) {
            if (!r.valid) continue;
            r = OfsReading();
            r.squal = run->ofs.has_squal ? 0 : -1;
          } else if (f.kind == FaultKind::kSqualZero) {
            r.valid = true;
            r.dx = r.dy = 0.0;
            r.squal = 0;
          } else {
            if (!r.valid) continue;
            r.dx = r.dx < 0.0 ? -128.0 : 127.0;
          }
          ++eff.readings_changed;
        }
      }
      break;
    }
    case FaultKind::kCameraOutliers: {
      if (!(f.fraction >= 0.0 && f.fraction <= 1.0))
        throw InputError("fault '" + f.name + "': fraction outside [0, 1]");
      const int n = static_cast<int>(run->camera.size());
      std::mt19937_64 rng(f.seed * 7919 + 17);
      std::uniform_real_distribution<double> u(0.0, 1.0);
      for (int j : Pick(static_cast<int>(std::lround(f.fraction * n)), 0, n, f.seed)) {
        CameraFix& fix = run->camera[j];
        const double dir = 2.0 * kPi * u(rng), len = 0.05 + 0.15 * u(rng);
        const double dyaw = (u(rng) < 0.5 ? -1.0 : 1.0) * (5.0 + 15.0 * u(rng)) * kDeg;
        fix.T_GB = SE2d(fix.T_GB.x() + len * std::cos(dir), fix.T_GB.y() + len * std::sin(dir),
                        fix.T_GB.yaw() + dyaw);
        if (!run->camera_outlier[j]) ++eff.fixes_changed;
        run->camera_outlier[j] = true;
      }
      break;
    }
    case FaultKind::kOutlierBeforeOutage:
    case FaultKind::kCameraOutage: {
      CheckInterval(f);
      if (f.kind == FaultKind::kOutlierBeforeOutage) {
        int last = -1;
        for (size_t j = 0; j < run->camera.size(); ++j) {
          if (run->camera[j].t < f.t_start) last = static_cast<int>(j);
        }
        if (last >= 0) {
          CameraFix& fix = run->camera[last];
          fix.T_GB = SE2d(fix.T_GB.x() + f.offset_s, fix.T_GB.y(), fix.T_GB.yaw());
          if (!run->camera_outlier[last]) ++eff.fixes_changed;
          run->camera_outlier[last] = true;
        }
      }
      SimRun& r = *run;
      std::vector<CameraFix> cam;
      std::vector<SE2d> cam_truth;
      std::vector<bool> outl;
      for (size_t j = 0; j < r.camera.size(); ++j) {
        if (Inside(f, r.camera[j].t)) {
          ++eff.fixes_removed;
          continue;
        }
        cam.push_back(r.camera[j]);
        if (!r.camera_truth.empty()) cam_truth.push_back(r.camera_truth[j]);
        outl.push_back(r.camera_outlier[j]);
      }
      r.camera = std::move(cam);
      r.camera_truth = std::move(cam_truth);
      r.camera_outlier = std::move(outl);
      break;
    }
    case FaultKind::kDuplicateTimestamps:
    case FaultKind::kBackwardsTimestamps: {
      if (f.count < 0) throw InputError("fault '" + f.name + "': negative count");
      std::vector<OfsEpoch>& ep = run->ofs.epochs;
      const int n = static_cast<int>(ep.size());
      if (f.kind == FaultKind::kDuplicateTimestamps) {
        const std::vector<int> at = Pick(f.count, 1, n, f.seed);
        std::vector<OfsEpoch> out;
        out.reserve(ep.size() + at.size());
        size_t a = 0;
        for (int k = 0; k < n; ++k) {
          out.push_back(ep[k]);
          if (a < at.size() && at[a] == k) {
            out.push_back(ep[k]);
            ++a;
            ++eff.epochs_added;
          }
        }
        ep = std::move(out);
      } else {
        // Pairs (k, k+1) with k even among the candidates, so that no two pairs overlap.
        std::vector<int> at = Pick(f.count, 1, std::max(1, (n - 2) / 2), f.seed);
        for (int p : at) {
          const int k = 2 * p;
          if (k + 1 >= n) continue;
          std::swap(ep[k], ep[k + 1]);
          ++eff.epochs_moved;
        }
      }
      break;
    }
    case FaultKind::kCameraClockOffset:
      for (CameraFix& fix : run->camera) {
        fix.t += f.offset_s;
        ++eff.fixes_changed;
      }
      break;
    case FaultKind::kTimeGap:
      for (OfsEpoch& e : run->ofs.epochs) {
        if (e.t >= f.t_start) e.t += f.offset_s;
      }
      for (CameraFix& fix : run->camera) {
        if (fix.t >= f.t_start) {
          fix.t += f.offset_s;
          ++eff.fixes_changed;
        }
      }
      for (TrajectoryPoint& p : run->truth.points) {
        if (p.t >= f.t_start) p.t += f.offset_s;
      }
      break;
    case FaultKind::kAbsurdCount:
      for (OfsEpoch& e : run->ofs.epochs) {
        if (e.t < f.t_start) continue;
        for (int i : f.sensors) {
          if (i < 0 || i >= static_cast<int>(e.readings.size())) {
            throw InputError("ApplyFault: sensor index outside the rig");
          }
          e.readings[i].valid = true;
          e.readings[i].dx = f.count;
          ++eff.readings_changed;
        }
        break;
      }
      break;
    case FaultKind::kBadFirstFix:
      if (!run->camera.empty()) {
        CameraFix& fix = run->camera.front();
        fix.T_GB = SE2d(fix.T_GB.x() + f.offset_s, fix.T_GB.y(), fix.T_GB.yaw());
        run->camera_outlier.front() = true;
        ++eff.fixes_changed;
      }
      break;
  }
  eff.fix_is_outlier = run->camera_outlier;
  return eff;
}

std::vector<Fault> StandardFaults(double duration_s) {
  if (!(duration_s >= 60.0)) throw InputError("StandardFaults: the run must last >= 60 s");
  const double t0 = 0.4 * duration_s;
  std::vector<Fault> v;
  auto add = [&v](Fault f) { v.push_back(std::move(f)); };
  Fault f = MakeFault("drop 1 sensor 10 s", FaultKind::kDropSensors, {1}, t0, t0 + 10.0);
  add(f);
  f = MakeFault("drop 2 sensors 10 s", FaultKind::kDropSensors, {1, 2}, t0, t0 + 10.0);
  add(f);
  f = MakeFault("drop all 3 sensors 10 s", FaultKind::kDropSensors, {0, 1, 2}, t0, t0 + 10.0);
  add(f);
  f = MakeFault("SQUAL zero 10 s", FaultKind::kSqualZero, {0}, t0, t0 + 10.0);
  add(f);
  f = MakeFault("saturation 2 s", FaultKind::kSaturation, {0}, t0, t0 + 2.0);
  add(f);
  f = MakeFault("camera outliers 5 %", FaultKind::kCameraOutliers);
  f.fraction = 0.05;
  add(f);
  f = MakeFault("camera outliers 20 %", FaultKind::kCameraOutliers);
  f.fraction = 0.20;
  add(f);
  f = MakeFault("camera outage 30 s", FaultKind::kCameraOutage, {}, t0, t0 + 30.0);
  add(f);
  f = MakeFault("duplicated timestamps x20", FaultKind::kDuplicateTimestamps);
  f.count = 20;
  add(f);
  f = MakeFault("backwards timestamps x20", FaultKind::kBackwardsTimestamps);
  f.count = 20;
  add(f);
  f = MakeFault("camera clock offset 50 ms", FaultKind::kCameraClockOffset);
  f.offset_s = 0.05;
  add(f);
  return v;
}

std::vector<Fault> HostileFaults(double duration_s) {
  if (!(duration_s >= 60.0)) throw InputError("HostileFaults: the run must last >= 60 s");
  const double t0 = 0.4 * duration_s;
  std::vector<Fault> v;
  Fault f = MakeFault("time gap 1000 s", FaultKind::kTimeGap, {}, t0, t0);
  f.offset_s = 1000.0;
  v.push_back(f);
  f = MakeFault("absurd count 30000", FaultKind::kAbsurdCount, {0}, t0, t0);
  f.count = 30000;
  v.push_back(f);
  f = MakeFault("bad first fix 1 m", FaultKind::kBadFirstFix);
  f.offset_s = 1.0;
  v.push_back(f);
  f = MakeFault("outlier 83 mm before a 20 s outage", FaultKind::kOutlierBeforeOutage, {}, t0,
                t0 + 20.0);
  f.offset_s = 0.083;
  v.push_back(f);
  return v;
}

}  // namespace ofsfuse::sim
