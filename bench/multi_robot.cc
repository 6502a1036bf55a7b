// Several robots under one camera (issue 16, docs/multi_robot.md): accuracy of the joint
// smoother against each robot's own batch smoother, relative-pose NEES over seeds, and the cost
// of N robots against one.
//
//   bench_multi_robot [--seeds M] [--robots N] [--duration S] [--camera-rate HZ]
//                     [--frame-sigma-xy M] [--frame-sigma-yaw DEG] [--own-sigma-scale K]
//                     [--survey-scale K] [--drift lostcount|additive|scale|none]
//                     [--count-sigma COUNTS]   (both estimators' count noise; default the rig's)
//
// Per seed: sim::SimulateFormation (phase2-like formation, OFS 100 Hz, lost counts, camera at
// --camera-rate, shared per-frame error --frame-sigma-*, survey error 3 mm / 0.2 deg), then the
// joint smoother (graph/multi_robot_smoother.h, with covariance) and the batch smoother of each
// robot alone on the same fixes with their marginal covariance. Relative position RMSE per pair
// (joint, and the difference of the independent smoothers), absolute RMSE per robot, the
// relative NEES averaged over seeds per epoch against its 95% band chi2(3M)/M (eval/metrics.h).
// Cost: the joint solve's wall time (build + solve, no covariance) for N robots against the
// same for robot 0 alone (the batch smoother, build + solve), one after the other in this
// process; printed as RATIO. Progress on stderr, tables on stdout.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/multi_robot_smoother.h"
#include "graph/smoother_config.h"
#include "sim/formation.h"

using namespace ofsfuse;

namespace {

struct Args {
  int seeds = 10, robots = 3;
  double duration = 120.0, camera_rate = 1.0;
  double frame_xy = 0.0015, frame_yaw_deg = 0.1, own_scale = 1.0, survey_scale = 1.0;
  double count_sigma = 0.0;  // <= 0: the rig's (0.5 counts)
  std::string drift = "lostcount";
  std::vector<std::string> sets;  // --set KEY=VALUE: smoother options
};

Args Parse(int argc, char** argv) {
  Args a;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string f = argv[i];
    const double v = std::atof(argv[i + 1]);
    if (f == "--drift") {
      a.drift = argv[i + 1];
      continue;
    }
    if (f == "--set") {  // the options registry, as `ofsfuse smooth --set`
      a.sets.push_back(argv[i + 1]);
      try {
        graph::BatchSmootherOptions probe;
        graph::ApplySmootherSettings(a.sets, "--set", &probe);
      } catch (const InputError& e) {
        std::fprintf(stderr, "%s\n", e.what());
        std::exit(2);
      }
      continue;
    }
    if (f == "--seeds") a.seeds = static_cast<int>(v);
    else if (f == "--robots") a.robots = static_cast<int>(v);
    else if (f == "--duration") a.duration = v;
    else if (f == "--camera-rate") a.camera_rate = v;
    else if (f == "--frame-sigma-xy") a.frame_xy = v;
    else if (f == "--frame-sigma-yaw") a.frame_yaw_deg = v;
    else if (f == "--own-sigma-scale") a.own_scale = v;
    else if (f == "--survey-scale") a.survey_scale = v;
    else if (f == "--count-sigma") a.count_sigma = v;
    else {
      std::fprintf(stderr, "unknown flag %s\n", f.c_str());
      std::exit(2);
    }
  }
  return a;
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double XyErr2(const SE2d& a, const SE2d& b) {
  return (a.translation() - b.translation()).squaredNorm();
}

}  // namespace

int main(int argc, char** argv) {
  const Args a = Parse(argc, argv);
  const int n = a.robots;
  std::vector<double> rel_joint, rel_ind, abs_joint, abs_ind;  // per seed, mean over pairs/robots
  std::vector<std::vector<double>> nees_rel;  // [seed][epoch] of pair (0, 1)
  double t_joint = 0.0, t_one = 0.0, t_decoupled = 0.0, t_joint_solve = 0.0;
  for (int s = 1; s <= a.seeds; ++s) {
    std::fprintf(stderr, "seed %d/%d\n", s, a.seeds);
    sim::FormationConfig c;
    c.base.seed = static_cast<std::uint64_t>(s);
    c.base.duration_s = a.duration;
    c.base.camera_rate_hz = a.camera_rate;
    c.robots = n;
    c.frame_sigma_xy_m = a.frame_xy;
    c.frame_sigma_yaw_rad = a.frame_yaw_deg * kPi / 180.0;
    c.own_sigma_scale = a.own_scale;
    c.survey_sigma_xy_m *= a.survey_scale;
    c.survey_sigma_yaw_rad *= a.survey_scale;
    c.base.drift = sim::ParseDrift(a.drift);
    const sim::FormationRun run = sim::SimulateFormation(c);
    std::vector<graph::RobotInput> in;
    for (int r = 0; r < n; ++r) {
      in.push_back({run.names[r], run.robots[r].rig, run.robots[r].ofs, run.robots[r].camera});
    }
    std::vector<graph::FrameCovariance> frames;
    for (const sim::SharedFrame& f : run.frames) frames.push_back({f.t, f.cov});
    graph::BatchSmootherOptions o;
    o.count_sigma = a.count_sigma;
    graph::ApplySmootherSettings(a.sets, "--set", &o);
    // Cost: no covariance on either side.
    auto t0 = std::chrono::steady_clock::now();
    (void)graph::BatchSmoother(o).Solve(in[0].rig, in[0].log, in[0].fixes);
    t_one += Seconds(t0);
    t0 = std::chrono::steady_clock::now();
    const graph::MultiRobotResult timed = graph::SolveMultiRobot(in, frames, o);
    t_joint += Seconds(t0);
    t_joint_solve += timed.solver.solve_time_s;
    t0 = std::chrono::steady_clock::now();
    (void)graph::SolveMultiRobot(in, {}, o);  // the same store without the frame corrections
    t_decoupled += Seconds(t0);
    // Accuracy.
    o.covariance = true;
    const graph::MultiRobotResult joint = graph::SolveMultiRobot(in, frames, o);
    graph::BatchSmootherOptions oa = o;
    oa.covariance = false;
    std::vector<graph::BatchSmootherResult> alone;
    for (int r = 0; r < n; ++r) {
      alone.push_back(graph::BatchSmoother(oa).Solve(in[r].rig, in[r].log, in[r].fixes));
    }
    double sj = 0, si = 0;
    int cnt = 0;
    std::vector<double> nees;
    for (const graph::RelativePose& rel : joint.relative) {
      if (rel.from >= rel.to) continue;
      const size_t e = static_cast<size_t>(std::lround(rel.t * 100.0));
      const SE2d truth = run.robots[rel.from].truth.points[e].T_GB.Between(
          run.robots[rel.to].truth.points[e].T_GB);
      const SE2d ind = alone[rel.from].trajectory.points[e].T_GB.Between(
          alone[rel.to].trajectory.points[e].T_GB);
      sj += XyErr2(rel.T, truth);
      si += XyErr2(ind, truth);
      ++cnt;
      if (rel.from == 0 && rel.to == 1 && joint.relative_has_cov) {
        const Eigen::Vector3d err(rel.T.x() - truth.x(), rel.T.y() - truth.y(),
                                  WrapAngle(rel.T.yaw() - truth.yaw()));
        nees.push_back(err.dot(rel.cov.ldlt().solve(err)));
      }
    }
    rel_joint.push_back(1e3 * std::sqrt(sj / cnt));
    rel_ind.push_back(1e3 * std::sqrt(si / cnt));
    nees_rel.push_back(nees);
    double aj = 0, ai = 0;
    int ca = 0;
    for (int r = 0; r < n; ++r) {
      for (size_t e = 0; e < run.robots[r].truth.points.size(); ++e) {
        aj += XyErr2(joint.trajectories[r].points[e].T_GB, run.robots[r].truth.points[e].T_GB);
        ai += XyErr2(alone[r].trajectory.points[e].T_GB, run.robots[r].truth.points[e].T_GB);
        ++ca;
      }
    }
    abs_joint.push_back(1e3 * std::sqrt(aj / ca));
    abs_ind.push_back(1e3 * std::sqrt(ai / ca));
    std::fprintf(stderr, "  relative %.3f vs %.3f mm, absolute %.3f vs %.3f mm\n",
                 rel_joint.back(), rel_ind.back(), abs_joint.back(), abs_ind.back());
  }
  auto mean = [](const std::vector<double>& v) {
    double s = 0;
    for (double x : v) s += x;
    return s / v.size();
  };
  std::printf("## %d robots, %.0f s, camera %.2g Hz, frame error %.2g mm / %.2g deg, own error "
              "x%.2g of tab. 5.4, survey x%.2g, drift %s, %d seeds\n\n",
              n, a.duration, a.camera_rate, 1e3 * a.frame_xy, a.frame_yaw_deg, a.own_scale,
              a.survey_scale, a.drift.c_str(), a.seeds);
  std::printf("| seed | relative xy RMSE joint mm | independent mm | ratio | absolute xy RMSE joint "
              "mm | per-robot mm |\n|---|---|---|---|---|---|\n");
  for (int s = 0; s < a.seeds; ++s) {
    std::printf("| %d | %.3f | %.3f | %.3f | %.3f | %.3f |\n", s + 1, rel_joint[s], rel_ind[s],
                rel_joint[s] / rel_ind[s], abs_joint[s], abs_ind[s]);
  }
  std::printf("| mean | %.3f | %.3f | %.3f | %.3f | %.3f |\n\n", mean(rel_joint), mean(rel_ind),
              mean(rel_joint) / mean(rel_ind), mean(abs_joint), mean(abs_ind));
  const eval::NeesConsistency nc = eval::EvaluateNeesConsistency(nees_rel);
  std::printf("relative NEES (pair r0-r1) over %d seeds: mean %.2f (expect 3), band [%.2f, %.2f], "
              "%.1f%% of epochs inside, %.1f%% above\n",
              nc.num_seeds, nc.mean_nees, nc.band_lo, nc.band_hi, 100 * nc.fraction_inside,
              100 * nc.fraction_above);
  std::printf("cost: joint %d robots %.3f s, robot 0 alone %.3f s (build + solve, sum over seeds): "
              "RATIO %.2f\n",
              n, t_joint, t_one, t_joint / t_one);
  std::printf("      of which the LM solve %.3f s; the same %d robots without frame corrections "
              "(decoupled) %.3f s: RATIO %.2f\n",
              t_joint_solve, n, t_decoupled, t_decoupled / t_one);
  return 0;
}
