// Fault matrix (issue 8 item 3, docs/reliability.md "Fault injection"): every fault of
// sim::StandardFaults run through the batch smoother, the EKF (+RTS) and the thesis KF, against
// the fault-free run of the same seed.
//
//   bench_fault_matrix [--seed N] [--duration S] [--camera-hz F] [--markdown]
//
// Per seed: sim::Simulate (phase2, lost counts, default 120 s, camera 1 Hz), then for the
// fault-free run and each fault (sim::ApplyFault on a copy): each estimator, eval::Evaluate
// against the fault-free truth. Estimator settings: the defaults, plus for the smoother
// squal_min 1 with squal_action drop and for the EKF min_squal 1, drop_saturated and rts (a
// SQUAL of 0 means "no surface"; the EKF's drop_saturated default is off). Prints one line per
// fault and estimator: finished (or the exception), RMSE and max position / yaw error, the
// change of the RMSE against the fault-free run, and what the estimator's summary reported.
// --markdown prints the table scripts/fault_table.sh puts into docs/reliability.md. Progress on
// stderr.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <functional>
#include <string>
#include <vector>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "core/error.h"
#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "sim/fault_injection.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

struct Outcome {
  bool finished = false;
  std::string error;  // exception text when not finished
  eval::Metrics m;
  std::string reported;  // the estimator's own counters
};

Outcome Run(const std::function<Trajectory(std::string*)>& estimator, const Trajectory& truth) {
  Outcome o;
  try {
    const Trajectory est = estimator(&o.reported);
    o.m = eval::Evaluate(truth, est);
    o.finished = std::isfinite(o.m.rmse_pos_m) && std::isfinite(o.m.max_yaw_deg);
    if (!o.finished) o.error = "non-finite error";
  } catch (const InputError& e) {
    o.error = std::string("InputError: ") + e.what();
  } catch (const std::exception& e) {
    o.error = std::string("exception: ") + e.what();
  }
  return o;
}

std::string SmootherReport(const graph::BatchSmootherResult& r) {
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "%d empty, %d low SQUAL, %d saturated, %d out of range readings; %d time gaps; "
                "%d epochs without reading; "
                "%d out of order; %d fixes gated; longest gap between fixes %.0f s; camera lag "
                "%.1f +- %.1f ms; %zu warnings",
                r.readings_empty, r.readings_squal, r.readings_saturated, r.readings_out_of_range,
                r.time_gaps, r.epochs_no_reading,
                r.epochs_out_of_order, r.camera_gated, r.max_fix_gap_s,
                1e3 * r.camera_time_offset_s, 1e3 * r.camera_time_offset_sd_s, r.warnings.size());
  return buf;
}

std::string EkfReport(const baseline::EkfSummary& s) {
  char buf[320];
  std::snprintf(buf, sizeof buf,
                "%d readings dropped, %d out of range; %d time gaps; %d intervals without "
                "reading; %d fixes gated; %d re-inits; mean NIS %.2f",
                s.readings_dropped, s.readings_out_of_range, s.time_gaps, s.epochs_no_reading,
                s.fixes_gated, s.reinitialisations,
                s.mean_fix_nis);
  return buf;
}

int Main(int argc, char** argv) {
  std::uint64_t seed = 1;
  double duration = 120.0, camera_hz = 1.0;
  bool markdown = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seed" && i + 1 < argc) {
      seed = std::strtoull(argv[++i], nullptr, 10);
    } else if (a == "--duration" && i + 1 < argc) {
      duration = std::atof(argv[++i]);
    } else if (a == "--camera-hz" && i + 1 < argc) {
      camera_hz = std::atof(argv[++i]);
    } else if (a == "--markdown") {
      markdown = true;
    } else {
      std::fprintf(stderr,
                   "usage: bench_fault_matrix [--seed N] [--duration S] [--camera-hz F] "
                   "[--markdown]\n");
      return 2;
    }
  }
  sim::SimConfig cfg;
  cfg.scenario = sim::Scenario::kPhase2;
  cfg.seed = seed;
  cfg.duration_s = duration;
  cfg.camera_rate_hz = camera_hz;
  const sim::SimRun clean = sim::Simulate(cfg);

  graph::BatchSmootherOptions so;
  so.squal_min = 1;
  so.squal_action = graph::SqualAction::kDrop;
  baseline::EkfOptions eo;
  eo.min_squal = 1;
  eo.drop_saturated = true;
  eo.rts = true;

  std::vector<sim::Fault> faults = sim::StandardFaults(duration);
  faults.insert(faults.begin(), sim::MakeFault("none (reference)", sim::FaultKind::kNone));
  for (const sim::Fault& f : sim::HostileFaults(duration)) faults.push_back(f);
  const char* names[3] = {"smoother", "EKF+RTS", "thesis KF"};
  std::vector<double> ref_rmse(3, 0.0);
  if (markdown) {
    std::printf("| fault | estimator | finished | RMSE pos mm | max pos mm | RMSE yaw deg | "
                "max yaw deg | RMSE vs no fault | reported |\n");
    std::printf("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | --- |\n");
  }
  for (const sim::Fault& f : faults) {
    sim::SimRun run = clean;
    const sim::FaultEffect eff = sim::ApplyFault(f, &run);
    std::fprintf(stderr, "fault_matrix: %s (%d readings, %d fixes changed, %d removed)\n",
                 f.name.c_str(), eff.readings_changed, eff.fixes_changed, eff.fixes_removed);
    const Outcome out[3] = {
        Run([&](std::string* rep) {
              const graph::BatchSmootherResult r =
                  graph::BatchSmoother(so).Solve(run.rig, run.ofs, run.camera);
              *rep = SmootherReport(r);
              return r.trajectory;
            },
            run.truth),
        Run([&](std::string* rep) {
              const baseline::EkfResult r = baseline::RunEkf(run.rig, run.ofs, run.camera, eo);
              *rep = EkfReport(r.summary);
              return r.best();
            },
            run.truth),
        Run([&](std::string* rep) {
              const baseline::ThesisKfResult r =
                  baseline::RunThesisKfDetailed(run.rig, run.ofs, run.camera);
              *rep = std::to_string(r.resets.size()) + " bias resets, " +
                     std::to_string(r.fixes_ignored) + " fixes ignored (no fault detection), " +
                     std::to_string(r.readings_implausible) + " implausible readings left out";
              return r.trajectory;
            },
            run.truth)};
    for (int e = 0; e < 3; ++e) {
      const Outcome& o = out[e];
      if (f.kind == sim::FaultKind::kNone) ref_rmse[e] = o.m.rmse_pos_m;
      const double rel = o.finished && ref_rmse[e] > 0.0
                             ? 100.0 * (o.m.rmse_pos_m / ref_rmse[e] - 1.0)
                             : std::nan("");
      if (markdown) {
        if (o.finished) {
          std::printf("| %s | %s | yes | %.2f | %.1f | %.3f | %.2f | %+.0f %% | %s |\n",
                      f.name.c_str(), names[e], 1e3 * o.m.rmse_pos_m, 1e3 * o.m.max_pos_m,
                      o.m.rmse_yaw_deg, o.m.max_yaw_deg, rel, o.reported.c_str());
        } else {
          std::printf("| %s | %s | no: %s | - | - | - | - | - | %s |\n", f.name.c_str(), names[e],
                      o.error.c_str(), o.reported.c_str());
        }
      } else {
        std::printf("%-28s %-10s %-4s rmse %8.2f mm max %8.1f mm yaw %7.3f/%7.2f deg %+6.0f %%  %s%s\n",
                    f.name.c_str(), names[e], o.finished ? "ok" : "FAIL", 1e3 * o.m.rmse_pos_m,
                    1e3 * o.m.max_pos_m, o.m.rmse_yaw_deg, o.m.max_yaw_deg, rel,
                    o.reported.c_str(), o.error.c_str());
      }
    }
  }
  return 0;
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) { return ofsfuse::Main(argc, argv); }
