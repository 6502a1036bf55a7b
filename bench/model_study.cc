// The smoother's model defaults chosen by held-out fixes (issue 14, docs/model_study.md).
//
//   bench_model_study [--seeds N] [--phase phase1|phase2|both] [--folds K] [--contiguous]
//                     [--squal-uninformative]
//                     [--config NAME:KEY=VALUE,KEY=VALUE]...
//                     [--ekf NAME:KEY=VALUE,...]... [--pm NAME:KEY=VALUE,...]...
//
// For every configuration (the defaults, named "default", plus each --config: the defaults with
// the listed options of the registry set, as `ofsfuse smooth --set`), phase and seed 1..N:
// sim::Simulate with the scenario defaults, then the k-fold held-out score of the batch smoother
// (research::KFoldHeldOut, interleaved folds, guard 1.5 median fix spacings as `ofsfuse drift`):
// the mean NLL and NEES of the held-out fixes, and their position RMSE. Choices are made on the
// held-out NLL, never on the truth. For reference only, the full fit's RMSE against the truth and
// its ratio to EKF+RTS (default options) are printed beside it. One row per configuration and
// phase: mean over seeds, and the number of seeds on which the configuration's held-out NLL is
// below the default's. Progress to stderr, the table to stdout.
//
// --contiguous: contiguous folds instead of interleaved (each held-out block is an outage of 1/K
// of the run: the score of what a model does without fixes).
// --squal-uninformative: the simulator's SQUAL does not see the bursts of lost counts
// (sim::SimConfig::squal_uninformative): the robustness check of the SQUAL rules.
// --ekf and --pm add rows for the EKF's model (baseline/ekf.h options, KEY one of EkfKeys()
// below; "NAME:" alone takes the defaults): --ekf runs EKF+RTS, --pm the same model as a factor
// graph solved by sparse LM (graph/process_model_smoother.h, the MAP smoother of that model:
// no gate, no twist ceiling). They are scored by the same folds; the EKF and the graph start at
// their first training fix, so when any such row is asked for, every row scores only the held-out
// fixes after the first training fix of their fold (the column "scored" gives their number).
// --window NAME:KEY=VALUE,... adds a row for the sliding-window smoother (`ofsfuse online
// --rate max --deterministic`, graph/sliding_window_smoother.h ReplaySlidingWindow; KEY a
// smoother option, or window_s): the training fixes replayed through the window, the held-out
// ones scored against its final (lagged) estimates; it starts at its first fix like the EKF.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "baseline/ekf.h"
#include "core/error.h"
#include "eval/drift_models.h"
#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/process_model_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "graph/smoother_options.h"
#include "research/cross_validation.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

struct Config {
  enum class Kind { kSmoother, kEkfRts, kProcessModel, kWindow };
  std::string name;
  std::vector<std::pair<std::string, std::string>> sets;
  Kind kind = Kind::kSmoother;
};

Config ParseConfig(const std::string& arg) {
  Config c;
  const size_t colon = arg.find(':');
  if (colon == std::string::npos) throw InputError("--config wants NAME:KEY=VALUE,...: " + arg);
  c.name = arg.substr(0, colon);
  std::string rest = arg.substr(colon + 1);
  size_t pos = 0;
  while (pos < rest.size()) {
    size_t comma = rest.find(',', pos);
    if (comma == std::string::npos) comma = rest.size();
    const std::string kv = rest.substr(pos, comma - pos);
    const size_t eq = kv.find('=');
    if (eq == std::string::npos) throw InputError("--config " + c.name + ": not KEY=VALUE: " + kv);
    c.sets.emplace_back(kv.substr(0, eq), kv.substr(eq + 1));
    pos = comma + 1;
  }
  return c;
}

graph::BatchSmootherOptions OptionsOf(const Config& c) {
  graph::BatchSmootherOptions o;
  for (const auto& [k, v] : c.sets) graph::SetOptionFromText(k, v, "--config " + c.name, &o);
  graph::ValidateOptions(o);
  return o;
}

// The window options of a --window row: the smoother's, and window_s.
graph::SlidingWindowOptions WindowOptionsOf(const Config& c) {
  graph::SlidingWindowOptions o;
  Config rest{c.name, {}};
  for (const auto& [k, v] : c.sets) {
    if (k == "window_s") {
      o.window_s = std::stod(v);
    } else {
      rest.sets.emplace_back(k, v);
    }
  }
  o.batch = OptionsOf(rest);
  return o;
}

// The EKF options a --ekf / --pm row may set.
baseline::EkfOptions EkfOptionsOf(const Config& c) {
  baseline::EkfOptions o;
  const std::map<std::string, double*> keys = {
      {"twist_rate_sigma_xy", &o.twist_rate_sigma_xy},
      {"twist_rate_sigma_yaw", &o.twist_rate_sigma_yaw},
      {"twist_sigma_max_xy", &o.twist_sigma_max_xy},
      {"twist_sigma_max_yaw", &o.twist_sigma_max_yaw},
      {"bias_additive_sigma0", &o.bias_additive_sigma0},
      {"bias_additive_rw", &o.bias_additive_rw},
      {"bias_scale_sigma0", &o.bias_scale_sigma0},
      {"bias_scale_rw", &o.bias_scale_rw},
      {"pose_sigma_xy", &o.pose_sigma_xy},
      {"pose_sigma_yaw", &o.pose_sigma_yaw},
      {"count_sigma", &o.count_sigma},
      {"gate_chi2", &o.gate_chi2},
      {"count_gate_chi2", &o.count_gate_chi2}};
  for (const auto& [k, v] : c.sets) {
    if (k == "bias_model") {
      o.bias_model = ParseBiasModel(v);
      continue;
    }
    const auto it = keys.find(k);
    if (it == keys.end()) throw InputError("--ekf/--pm " + c.name + ": unknown key " + k);
    *it->second = std::stod(v);
  }
  o.rts = true;
  return o;
}

// k-fold held-out residuals of an estimator that starts at its first fix (EKF+RTS, the process
// model): the held-out fixes before the first training fix of their fold are not scored
// (scored[j] false).
std::vector<eval::HeldOutResidual> KFoldFromFirstFix(
    const Config& c, const Rig& rig, const OfsLog& log, const std::vector<CameraFix>& fixes,
    const std::vector<int>& fold, int folds, double guard, std::vector<char>* scored) {
  const bool window = c.kind == Config::Kind::kWindow;
  const baseline::EkfOptions o = window ? baseline::EkfOptions() : EkfOptionsOf(c);
  std::vector<eval::HeldOutResidual> res(fixes.size());
  for (int f = 0; f < folds; ++f) {
    std::vector<CameraFix> train;
    for (int j : research::TrainingFixes(fixes, fold, f, guard)) train.push_back(fixes[j]);
    const Trajectory est =
        window ? graph::ReplaySlidingWindow(rig, log, train, WindowOptionsOf(c)).final_estimates
        : c.kind == Config::Kind::kEkfRts
            ? baseline::RunEkf(rig, log, train, o).best()
            : graph::RunProcessModelSmoother(rig, log, train, o).smoothed;
    for (size_t j = 0; j < fixes.size(); ++j) {
      if (fold[j] != f) continue;
      (*scored)[j] = !train.empty() && fixes[j].t >= train.front().t;
      if ((*scored)[j]) res[j] = eval::PredictFix(est, fixes[j], CameraFixCovariance(rig, fixes[j]));
    }
  }
  return res;
}

double MedianSpacing(const std::vector<CameraFix>& fixes) {
  std::vector<double> d;
  for (size_t j = 1; j < fixes.size(); ++j) d.push_back(fixes[j].t - fixes[j - 1].t);
  if (d.empty()) return 0.0;
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return d[d.size() / 2];
}

struct Cell {
  double nll = 0, nees = 0, heldout_rmse_mm = 0, truth_rmse_mm = 0, truth_yaw_deg = 0,
         ratio_rts = 0;
  int scored = 0;  // held-out fixes scored
};

int Main(int argc, char** argv) {
  int seeds = 5, folds = 5;
  std::string phase = "both";
  eval::FoldScheme scheme = eval::FoldScheme::kInterleaved;
  bool squal_uninformative = false;
  std::vector<Config> configs = {Config{"default", {}}};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seeds" && i + 1 < argc) {
      seeds = std::atoi(argv[++i]);
    } else if (a == "--folds" && i + 1 < argc) {
      folds = std::atoi(argv[++i]);
    } else if (a == "--contiguous") {
      // Contiguous folds: each held-out block is a camera outage of 1/K of the run.
      scheme = eval::FoldScheme::kContiguous;
    } else if (a == "--squal-uninformative") {
      squal_uninformative = true;
    } else if (a == "--phase" && i + 1 < argc) {
      phase = argv[++i];
    } else if (a == "--config" && i + 1 < argc) {
      configs.push_back(ParseConfig(argv[++i]));
    } else if ((a == "--ekf" || a == "--pm") && i + 1 < argc) {
      configs.push_back(ParseConfig(argv[++i]));
      configs.back().kind = a == "--ekf" ? Config::Kind::kEkfRts : Config::Kind::kProcessModel;
      EkfOptionsOf(configs.back());  // validates the keys
    } else if (a == "--window" && i + 1 < argc) {
      configs.push_back(ParseConfig(argv[++i]));
      configs.back().kind = Config::Kind::kWindow;
      WindowOptionsOf(configs.back());  // validates the keys
    } else {
      std::fprintf(stderr,
                   "usage: bench_model_study [--seeds N] [--phase phase1|phase2|both] "
                   "[--folds K] [--contiguous] [--squal-uninformative] [--config NAME:KEY=VALUE,...]... [--ekf NAME:KEY=VALUE,...]... "
                   "[--pm NAME:KEY=VALUE,...]... [--window NAME:KEY=VALUE,...]...\n");
      return 2;
    }
  }
  if (seeds < 1 || folds < 2 || (phase != "phase1" && phase != "phase2" && phase != "both")) {
    std::fprintf(stderr, "bad --seeds, --folds or --phase\n");
    return 2;
  }
  std::vector<graph::BatchSmootherOptions> options;
  bool from_first_fix = false;
  for (const Config& c : configs) {
    options.push_back(c.kind == Config::Kind::kSmoother ? OptionsOf(Config{c.name, c.sets})
                                                        : graph::BatchSmootherOptions());
    from_first_fix = from_first_fix || c.kind != Config::Kind::kSmoother;
  }
  std::vector<std::string> phases;
  if (phase != "phase2") phases.push_back("phase1");
  if (phase != "phase1") phases.push_back("phase2");

  std::printf("| config | phase | held-out NLL | NLL < default | held-out NEES | held-out pos "
              "RMSE mm | truth pos RMSE mm | truth yaw RMSE deg | / EKF+RTS (worst) | scored |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|\n");
  for (const std::string& ph : phases) {
    // cells[config][seed]
    std::vector<std::vector<Cell>> cells(configs.size());
    for (int seed = 1; seed <= seeds; ++seed) {
      sim::SimConfig sc;
      sc.scenario = sim::ParseScenario(ph);
      sc.seed = static_cast<std::uint64_t>(seed);
      sc.squal_uninformative = squal_uninformative;
      const sim::SimRun run = sim::Simulate(sc);
      const std::vector<CameraFix> fixes = research::FixesInSpan(run.ofs, run.camera);
      const double guard = 1.5 * MedianSpacing(fixes);
      baseline::EkfOptions eo;
      eo.rts = true;
      const double rts_mm =
          1e3 *
          eval::Evaluate(run.truth, baseline::RunEkf(run.rig, run.ofs, run.camera, eo).best())
              .rmse_pos_m;
      const std::vector<int> fold =
          eval::AssignFolds(static_cast<int>(fixes.size()), folds, scheme);
      for (size_t c = 0; c < configs.size(); ++c) {
        Cell cell;
        std::vector<char> scored(fixes.size(), 1);
        std::vector<eval::HeldOutResidual> res;
        Trajectory full;
        if (configs[c].kind == Config::Kind::kSmoother) {
          res = research::KFoldHeldOut(options[c], run.rig, run.ofs, fixes, folds, scheme, guard);
          full = graph::BatchSmoother(options[c]).Solve(run.rig, run.ofs, run.camera).trajectory;
        } else if (configs[c].kind == Config::Kind::kWindow) {
          res = KFoldFromFirstFix(configs[c], run.rig, run.ofs, fixes, fold, folds, guard, &scored);
          full = graph::ReplaySlidingWindow(run.rig, run.ofs, run.camera,
                                            WindowOptionsOf(configs[c]))
                     .final_estimates;
        } else {
          res = KFoldFromFirstFix(configs[c], run.rig, run.ofs, fixes, fold, folds, guard, &scored);
          const baseline::EkfOptions eo2 = EkfOptionsOf(configs[c]);
          full = configs[c].kind == Config::Kind::kEkfRts
                     ? baseline::RunEkf(run.rig, run.ofs, run.camera, eo2).best()
                     : graph::RunProcessModelSmoother(run.rig, run.ofs, run.camera, eo2).smoothed;
        }
        if (from_first_fix) {
          // The common subset: after the first training fix of each fold.
          for (int f = 0; f < folds; ++f) {
            const std::vector<int> train = research::TrainingFixes(fixes, fold, f, guard);
            for (size_t j = 0; j < fixes.size(); ++j) {
              if (fold[j] == f && (train.empty() || fixes[j].t < fixes[train.front()].t)) {
                scored[j] = 0;
              }
            }
          }
        }
        std::vector<eval::HeldOutResidual> kept;
        for (size_t j = 0; j < res.size(); ++j) {
          if (scored[j]) kept.push_back(res[j]);
        }
        const eval::HeldOutScore s = eval::ScoreHeldOut(kept);
        cell.scored = s.n;
        cell.nll = s.mean_nll;
        cell.nees = s.mean_nees;
        cell.heldout_rmse_mm = 1e3 * s.rmse_pos_m;
        const eval::Metrics m = eval::Evaluate(run.truth, full);
        cell.truth_rmse_mm = 1e3 * m.rmse_pos_m;
        cell.truth_yaw_deg = m.rmse_yaw_deg;
        cell.ratio_rts = cell.truth_rmse_mm / rts_mm;
        cells[c].push_back(cell);
        std::fprintf(stderr,
                     "model_study: %s seed %d %s: held-out NLL %.3f NEES %.2f RMSE %.2f mm; "
                     "truth %.2f mm (%.2fx EKF+RTS)\n",
                     ph.c_str(), seed, configs[c].name.c_str(), cell.nll, cell.nees,
                     cell.heldout_rmse_mm, cell.truth_rmse_mm, cell.ratio_rts);
      }
    }
    for (size_t c = 0; c < configs.size(); ++c) {
      Cell mean;
      double worst_ratio = 0;
      int better = 0, scored = 0;
      for (int s = 0; s < seeds; ++s) {
        const Cell& x = cells[c][s];
        mean.nll += x.nll / seeds;
        mean.nees += x.nees / seeds;
        mean.heldout_rmse_mm += x.heldout_rmse_mm / seeds;
        mean.truth_rmse_mm += x.truth_rmse_mm / seeds;
        mean.truth_yaw_deg += x.truth_yaw_deg / seeds;
        mean.ratio_rts += x.ratio_rts / seeds;
        worst_ratio = std::max(worst_ratio, x.ratio_rts);
        if (x.nll < cells[0][s].nll) ++better;
        scored += x.scored;
      }
      std::printf("| %s | %s | %.3f | %d/%d | %.2f | %.2f | %.2f | %.3f | %.2f (%.2f) | %d |\n",
                  configs[c].name.c_str(), ph.c_str(), mean.nll, better, seeds, mean.nees,
                  mean.heldout_rmse_mm, mean.truth_rmse_mm, mean.truth_yaw_deg, mean.ratio_rts,
                  worst_ratio, scored);
    }
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) {
  try {
    return ofsfuse::Main(argc, argv);
  } catch (const ofsfuse::InputError& e) {
    std::fprintf(stderr, "bench_model_study: %s\n", e.what());
    return 2;
  }
}
