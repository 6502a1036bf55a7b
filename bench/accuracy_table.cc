// Accuracy of every estimator over simulator seeds (bench/README.md "Accuracy: all estimators
// over seeds").
//
//   bench_accuracy_table [--seeds N] [--phase phase1|phase2|both] [--no-robustness]
//
// Per seed and phase: sim::Simulate with the scenario's defaults (phase2: 120 s, OFS 100 Hz,
// camera 0.2 Hz, lost counts), then dead reckoning (sim::DeadReckon from the first fix pose),
// the thesis KF, the EKF (forward and RTS), the batch smoother (with covariance) and the camera
// alone (fix - truth at the fix times), each evaluated against truth with eval::Evaluate. Prints
// a markdown table of the mean and worst over seeds; run time is process CPU time (all threads)
// per estimator and its ratio to the thesis KF's. Robustness rows (phase2 only): 5% of the fixes
// made gross outliers of 5-10 cm / 5-10 deg (the simulator draws 5-20 cm / 5-20 deg; the bench
// shrinks the drawn excess by 3 on the flagged fixes, keeping direction and sign), and sensor 0
// dropped for 10 s (t in [50, 60) s); both against the clean run of the same seed.
// Progress goes to stderr, the table to stdout.
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "core/error.h"
#include "core/se2.h"
#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/smoother_config.h"
#include "graph/smoother_options.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

constexpr double kDeg = kPi / 180.0;

double CpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

struct Row {
  double rmse_pos_mm = 0, rmse_yaw_deg = 0, max_pos_mm = 0, max_yaw_deg = 0;
  double nees = std::numeric_limits<double>::quiet_NaN();
  double cpu_s = std::numeric_limits<double>::quiet_NaN();
};

Row FromMetrics(const eval::Metrics& m, double cpu_s) {
  Row r;
  r.rmse_pos_mm = 1e3 * m.rmse_pos_m;
  r.rmse_yaw_deg = m.rmse_yaw_deg;
  r.max_pos_mm = 1e3 * m.max_pos_m;
  r.max_yaw_deg = m.max_yaw_deg;
  r.nees = m.mean_nees;
  r.cpu_s = cpu_s;
  return r;
}

// The camera alone: e = fix - truth at each fix time (additive in G, yaw wrapped).
Row CameraRow(const sim::SimRun& run) {
  Row r;
  double se_pos = 0, se_yaw = 0;
  const size_t n = run.camera.size();
  for (size_t j = 0; j < n; ++j) {
    const SE2d& f = run.camera[j].T_GB;
    const SE2d& t = run.camera_truth[j];
    const double dp = (f.translation() - t.translation()).norm();
    const double dyaw = std::abs(WrapAngle(f.yaw() - t.yaw())) / kDeg;
    se_pos += dp * dp;
    se_yaw += dyaw * dyaw;
    r.max_pos_mm = std::max(r.max_pos_mm, 1e3 * dp);
    r.max_yaw_deg = std::max(r.max_yaw_deg, dyaw);
  }
  r.rmse_pos_mm = 1e3 * std::sqrt(se_pos / n);
  r.rmse_yaw_deg = std::sqrt(se_yaw / n);
  return r;
}

// Smoother options: the defaults with covariance, then every --set KEY=VALUE of the command line
// (the options registry, as `ofsfuse smooth --set`), so a study runs from this one program.
std::vector<std::string> g_smoother_sets;

graph::BatchSmootherOptions SmootherOptions() {
  graph::BatchSmootherOptions o;
  o.covariance = true;
  graph::ApplySmootherSettings(g_smoother_sets, "--set", &o);
  graph::ValidateOptions(o);
  return o;
}

// Runs the smoother; cpu_s the process CPU time of Solve (both threads).
Row RunSmoother(const sim::SimRun& run, std::vector<std::string>* warnings = nullptr) {
  const double c0 = CpuSeconds();
  const graph::BatchSmootherResult res =
      graph::BatchSmoother(SmootherOptions()).Solve(run.rig, run.ofs, run.camera);
  const double cpu = CpuSeconds() - c0;
  if (warnings) *warnings = res.warnings;
  return FromMetrics(eval::Evaluate(run.truth, res.trajectory), cpu);
}

const std::vector<std::string> kEstimators = {"camera alone",  "dead reckoning", "thesis KF",
                                              "EKF filtered",  "EKF + RTS",      "batch smoother"};

std::map<std::string, Row> RunAll(const sim::SimRun& run) {
  std::map<std::string, Row> rows;
  rows["camera alone"] = CameraRow(run);
  {
    const double c0 = CpuSeconds();
    const Trajectory dr = sim::DeadReckon(run.rig, run.ofs, run.camera.front().T_GB);
    rows["dead reckoning"] = FromMetrics(eval::Evaluate(run.truth, dr), CpuSeconds() - c0);
  }
  {
    const double c0 = CpuSeconds();
    const Trajectory kf = baseline::RunThesisKf(run.rig, run.ofs, run.camera);
    rows["thesis KF"] = FromMetrics(eval::Evaluate(run.truth, kf), CpuSeconds() - c0);
  }
  {
    baseline::EkfOptions o;
    o.rts = false;
    double c0 = CpuSeconds();
    const baseline::EkfResult f = baseline::RunEkf(run.rig, run.ofs, run.camera, o);
    rows["EKF filtered"] = FromMetrics(eval::Evaluate(run.truth, f.filtered), CpuSeconds() - c0);
    o.rts = true;
    c0 = CpuSeconds();
    const baseline::EkfResult s = baseline::RunEkf(run.rig, run.ofs, run.camera, o);
    rows["EKF + RTS"] = FromMetrics(eval::Evaluate(run.truth, s.best()), CpuSeconds() - c0);
  }
  rows["batch smoother"] = RunSmoother(run);
  return rows;
}

// Shrinks each flagged outlier's drawn excess (5-20 cm, 5-20 deg) to 5-10 cm, 5-10 deg:
// len' = 5 cm + (len - 5 cm) / 3 on the error's translation, the same on |yaw|, direction kept.
// The Gaussian camera noise is part of the error and is shrunk alike (<= 1% of the outlier).
void ShrinkOutliers(sim::SimRun* run) {
  for (size_t j = 0; j < run->camera.size(); ++j) {
    if (!run->camera_outlier[j]) continue;
    const SE2d& t = run->camera_truth[j];
    SE2d& f = run->camera[j].T_GB;
    Eigen::Vector2d e = f.translation() - t.translation();
    const double len = e.norm();
    if (len > 0.05) e *= (0.05 + (len - 0.05) / 3.0) / len;
    double eyaw = WrapAngle(f.yaw() - t.yaw());
    const double a = std::abs(eyaw);
    if (a > 5 * kDeg) eyaw = std::copysign(5 * kDeg + (a - 5 * kDeg) / 3.0, eyaw);
    f = SE2d(t.x() + e.x(), t.y() + e.y(), t.yaw() + eyaw);
  }
}

std::string Fmt(double v, const char* f = "%.2f") {
  if (!std::isfinite(v)) return "-";
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

struct Stat {
  double mean = 0, worst = 0;
};
Stat MeanWorst(const std::vector<Row>& rows, double Row::*field) {
  Stat s;
  s.worst = -std::numeric_limits<double>::infinity();
  int n = 0;
  for (const Row& r : rows) {
    const double v = r.*field;
    if (!std::isfinite(v)) continue;
    s.mean += v;
    s.worst = std::max(s.worst, v);
    ++n;
  }
  if (n == 0) return {std::numeric_limits<double>::quiet_NaN(),
                      std::numeric_limits<double>::quiet_NaN()};
  s.mean /= n;
  return s;
}
std::string MW(const std::vector<Row>& rows, double Row::*field) {
  const Stat s = MeanWorst(rows, field);
  if (!std::isfinite(s.mean)) return "-";
  return Fmt(s.mean) + " / " + Fmt(s.worst);
}

int Main(int argc, char** argv) {
  int seeds = 10;
  std::string phase = "both";
  bool robustness = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seeds" && i + 1 < argc) {
      seeds = std::atoi(argv[++i]);
    } else if (a == "--phase" && i + 1 < argc) {
      phase = argv[++i];
    } else if (a == "--no-robustness") {
      robustness = false;
    } else if (a == "--set" && i + 1 < argc) {
      g_smoother_sets.push_back(argv[++i]);
      try {
        graph::BatchSmootherOptions probe;
        graph::ApplySmootherSettings(g_smoother_sets, "--set", &probe);
      } catch (const InputError& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 2;
      }
    } else {
      std::fprintf(stderr,
                   "usage: bench_accuracy_table [--seeds N] [--phase phase1|phase2|both] "
                   "[--no-robustness] [--set KEY=VALUE]...\n");
      return 2;
    }
  }
  if (seeds < 1 || (phase != "phase1" && phase != "phase2" && phase != "both")) {
    std::fprintf(stderr, "bad --seeds or --phase\n");
    return 2;
  }
  std::vector<std::string> phases;
  if (phase != "phase2") phases.push_back("phase1");
  if (phase != "phase1") phases.push_back("phase2");

  // 95% band of the mean NEES of M independent 3-dof runs' seed means is not what we have here
  // (each run's mean is over correlated epochs); the band printed is the per-seed-averaged one
  // of eval::EvaluateNeesConsistency for reference: [chi2^-1(0.025; 3M)/M, chi2^-1(0.975; 3M)/M].
  const double band_lo = eval::ChiSquareQuantile(0.025, 3 * seeds) / seeds;
  const double band_hi = eval::ChiSquareQuantile(0.975, 3 * seeds) / seeds;

  for (const std::string& ph : phases) {
    std::map<std::string, std::vector<Row>> all;
    std::vector<double> outlier_growth_pct, dropout_growth_pct, outlier_rmse, dropout_rmse;
    std::vector<double> clean_rmse;
    int outliers_total = 0;
    for (int s = 1; s <= seeds; ++s) {
      sim::SimConfig cfg;
      cfg.scenario = sim::ParseScenario(ph);
      cfg.seed = static_cast<std::uint64_t>(s);
      const double w0 = CpuSeconds();
      const sim::SimRun run = sim::Simulate(cfg);
      std::map<std::string, Row> rows = RunAll(run);
      for (auto& kv : rows) all[kv.first].push_back(kv.second);
      std::fprintf(stderr, "%s seed %d: KF %.2f mm, EKF+RTS %.2f mm, smoother %.2f mm (%.1f s)\n",
                   ph.c_str(), s, rows["thesis KF"].rmse_pos_mm, rows["EKF + RTS"].rmse_pos_mm,
                   rows["batch smoother"].rmse_pos_mm, CpuSeconds() - w0);
      if (robustness && ph == "phase2") {
        const double clean = rows["batch smoother"].rmse_pos_mm;
        clean_rmse.push_back(clean);
        sim::SimConfig co = cfg;
        co.camera_outlier_fraction = 0.05;
        sim::SimRun ro = sim::Simulate(co);
        ShrinkOutliers(&ro);
        outliers_total += static_cast<int>(
            std::count(ro.camera_outlier.begin(), ro.camera_outlier.end(), true));
        const Row r_out = RunSmoother(ro);
        outlier_rmse.push_back(r_out.rmse_pos_mm);
        outlier_growth_pct.push_back(100.0 * (r_out.rmse_pos_mm / clean - 1.0));
        sim::SimConfig cd = cfg;
        cd.dropouts.push_back(sim::Dropout{0, 50.0, 60.0});
        const sim::SimRun rd = sim::Simulate(cd);
        std::vector<std::string> warn;
        const Row r_drop = RunSmoother(rd, &warn);
        dropout_rmse.push_back(r_drop.rmse_pos_mm);
        dropout_growth_pct.push_back(100.0 * (r_drop.rmse_pos_mm / clean - 1.0));
        std::fprintf(stderr, "  outliers: %.2f mm (%+.1f%%), dropout: %.2f mm (%+.1f%%), %zu warn\n",
                     r_out.rmse_pos_mm, outlier_growth_pct.back(), r_drop.rmse_pos_mm,
                     dropout_growth_pct.back(), warn.size());
      }
    }
    const double kf_cpu = MeanWorst(all["thesis KF"], &Row::cpu_s).mean;
    std::printf("\n### %s, %d seeds (mean / worst over seeds)\n\n", ph.c_str(), seeds);
    std::printf("| estimator | pos RMSE mm | yaw RMSE deg | max pos mm | max yaw deg | "
                "mean NEES | CPU s | CPU / KF |\n");
    std::printf("|---|---|---|---|---|---|---|---|\n");
    for (const std::string& name : kEstimators) {
      const std::vector<Row>& rows = all[name];
      const Stat cpu = MeanWorst(rows, &Row::cpu_s);
      std::printf("| %s | %s | %s | %s | %s | %s | %s | %s |\n", name.c_str(),
                  MW(rows, &Row::rmse_pos_mm).c_str(), MW(rows, &Row::rmse_yaw_deg).c_str(),
                  MW(rows, &Row::max_pos_mm).c_str(), MW(rows, &Row::max_yaw_deg).c_str(),
                  MW(rows, &Row::nees).c_str(), Fmt(cpu.mean, "%.4f").c_str(),
                  Fmt(cpu.mean / kf_cpu, "%.1f").c_str());
    }
    std::printf("\nMean-NEES 95%% band for %d seeds x 3 dof: [%.2f, %.2f] (mean NEES of a "
                "consistent 3-dof estimator: 3).\n",
                seeds, band_lo, band_hi);
    if (!outlier_rmse.empty()) {
      auto mw = [](const std::vector<double>& v) {
        double m = 0, w = -1e300;
        for (double x : v) m += x, w = std::max(w, x);
        return Fmt(m / v.size()) + " / " + Fmt(w);
      };
      std::printf("\nRobustness (phase2, batch smoother, mean / worst over seeds; clean RMSE "
                  "%s mm):\n\n",
                  mw(clean_rmse).c_str());
      std::printf("| perturbation | smoother pos RMSE mm | growth vs clean %% |\n|---|---|---|\n");
      std::printf("| 5%% camera outliers 5-10 cm, 5-10 deg (%d outliers in all seeds) | %s | %s |\n",
                  outliers_total, mw(outlier_rmse).c_str(), mw(outlier_growth_pct).c_str());
      std::printf("| sensor 0 dropped for 10 s (t 50-60 s) | %s | %s |\n",
                  mw(dropout_rmse).c_str(), mw(dropout_growth_pct).c_str());
    }
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) { return ofsfuse::Main(argc, argv); }
