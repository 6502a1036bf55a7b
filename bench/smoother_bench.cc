// Batch smoother benchmark (issue 3, DESIGN.md "Estimators": a 1-hour 100 Hz log in < 4 s and
// < 1 GB without covariance, covariance timed separately).
//
//   smoother_bench [--duration S] [--seed N] [--no-naive] [--no-cov] [--solver sparse-lm|ceres]
//                  [--function-tolerance F]
//
// Simulates one phase2 run (100 Hz OFS, 3 sensors, camera at 0.2 Hz, lost counts) and times, each
// in its own forked child so that every peak RSS (getrusage of the child) is its own:
//   naive     the straightforward smoother: autodiff functors (CreateAutoDiff), one residual
//             block per sensor per epoch, Ceres' default Problem and Solver options except
//             SPARSE_NORMAL_CHOLESKY on SuiteSparse; the same graph and initial guess as
//             graph::BatchSmoother, so the ratio measures the implementation, not the model;
//   smoother  graph::BatchSmoother with default options (no covariance; --solver picks the
//             solver, default sparse-lm);
//   +cov      the same with options.covariance (the covariance time printed apart).
// The RATIO smoother / naive is measured in the same run, so machine load mostly cancels. The
// children inherit the simulated log: "rss" is the child's peak, "rss-log" subtracts the
// parent's RSS at fork time (the log and truth in memory).
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <ceres/ceres.h>

#include "factors/bias_prior_factor.h"
#include "factors/bias_random_walk_factor.h"
#include "factors/camera_pose_factor.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/motion_smoothness_factor.h"
#include "factors/ofs_count_factor.h"
#include "factors/pose_prior_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"
#include "graph/batch_smoother.h"
#include "graph/solver/huge_pages.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point a) {
  return std::chrono::duration<double>(Clock::now() - a).count();
}

struct Figures {
  double build_s = 0.0, solve_s = 0.0, cov_s = 0.0;
  double cpu_s = 0.0;  // the child's user + system CPU time (all threads), from wait4
  double rmse_xy_m = 0.0, rmse_yaw_rad = 0.0;
  double final_cost = 0.0;
  int iterations = 0;
  int usable = 0;
};

template <typename GetPose>
void Accuracy(const sim::SimRun& run, GetPose pose_at, Figures* f) {
  double xy = 0.0, yaw = 0.0;
  const size_t n = run.truth.points.size();
  for (size_t k = 0; k < n; ++k) {
    const SE2d est = pose_at(k), truth = run.truth.points[k].T_GB;
    xy += (est.translation() - truth.translation()).squaredNorm();
    yaw += std::pow(WrapAngle(est.yaw() - truth.yaw()), 2);
  }
  f->rmse_xy_m = std::sqrt(xy / n);
  f->rmse_yaw_rad = std::sqrt(yaw / n);
}

// The naive baseline: graph::BatchSmoother's graph (default options: scale bias, nodes every
// 1 s, Huber OFS and camera losses, motion factor, weak first-pose prior), written the
// straightforward way.
Figures RunNaive(const sim::SimRun& run) {
  const graph::BatchSmootherOptions o;
  const Rig& rig = run.rig;
  const OfsLog& log = run.ofs;
  const auto t0 = Clock::now();
  const int n = static_cast<int>(log.epochs.size());
  const int ns = static_cast<int>(rig.sensors.size());
  const std::vector<SE2d> guess = graph::DeadReckoningGuess(rig, log, run.camera, std::nullopt);
  std::vector<std::array<double, 3>> poses(n);
  for (int k = 0; k < n; ++k) guess[k].ToArray(poses[k].data());
  const double t_first = log.epochs.front().t, t_last = log.epochs.back().t;
  const int n_nodes = static_cast<int>(std::floor((t_last - t_first) / o.bias_dt_s)) + 1;
  std::vector<std::array<double, 2>> s_nodes(n_nodes * ns, {0.0, 0.0});

  ceres::Problem problem;
  auto* manifold = new factors::Se2Manifold;  // the problem deletes it once
  for (auto& p : poses) problem.AddParameterBlock(p.data(), 3, manifold);
  ceres::LossFunction* ofs_loss = new ceres::HuberLoss(o.ofs_loss_scale);
  ceres::LossFunction* cam_loss = new ceres::HuberLoss(o.camera_loss_scale);
  const Eigen::Matrix2d S = Eigen::Matrix2d::Identity() / rig.count_sigma;
  for (int k = 1; k < n; ++k) {
    const double dt = log.epochs[k].t - log.epochs[k - 1].t;
    const int j = std::min(n_nodes - 1,
                           static_cast<int>(std::floor((log.epochs[k].t - t_first) / o.bias_dt_s +
                                                       1e-9)));
    for (int i = 0; i < ns; ++i) {
      const OfsReading& r = log.epochs[k].readings[i];
      if (!r.valid || r.dx <= -128.0 || r.dx >= 127.0 || r.dy <= -128.0 || r.dy >= 127.0) continue;
      std::vector<double*> blocks{poses[k - 1].data(), poses[k].data(),
                                  s_nodes[j * ns + i].data()};
      problem.AddResidualBlock(
          factors::OfsCountFactor::CreateAutoDiff(BiasModel::kScale, rig.sensors[i],
                                                  Eigen::Vector2d(r.dx, r.dy), dt, S),
          ofs_loss, blocks);
    }
  }
  std::vector<double> t(n);
  for (int k = 0; k < n; ++k) t[k] = log.epochs[k].t;
  for (const CameraFix& f : run.camera) {
    if (!(f.t >= t_first && f.t <= t_last)) continue;
    const Eigen::Matrix3d si = factors::SqrtInformation<3>(f.cov);
    const Eigen::Vector3d z(f.T_GB.x(), f.T_GB.y(), f.T_GB.yaw());
    const int k = std::clamp(
        static_cast<int>(std::upper_bound(t.begin(), t.end(), f.t) - t.begin()) - 1, 0, n - 2);
    const double s = (f.t - t[k]) / (t[k + 1] - t[k]);
    problem.AddResidualBlock(factors::InterpolatedCameraPoseFactor::Create(z, s, si), cam_loss,
                             poses[k].data(), poses[k + 1].data());
  }
  for (int k = 0; k + 2 < n; ++k) {
    problem.AddResidualBlock(
        factors::MotionSmoothnessFactor::CreateAutoDiff(t[k + 1] - t[k], t[k + 2] - t[k + 1],
                                                        o.motion_sigma_xy, o.motion_sigma_yaw),
        nullptr, poses[k].data(), poses[k + 1].data(), poses[k + 2].data());
  }
  problem.AddResidualBlock(
      factors::PosePriorFactor::Create(
          Eigen::Vector3d(poses[0][0], poses[0][1], poses[0][2]),
          factors::SqrtInformationFromSigmas<3>(
              Eigen::Vector3d(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw))),
      nullptr, poses[0].data());
  for (int i = 0; i < ns; ++i) {
    problem.AddResidualBlock(factors::BiasPriorFactor::Create(o.bias_prior_sigma_scale), nullptr,
                             s_nodes[i].data());
    for (int j = 0; j + 1 < n_nodes; ++j) {
      problem.AddResidualBlock(
          factors::BiasRandomWalkFactor::Create(o.bias_rw_sigma_scale, o.bias_dt_s), nullptr,
          s_nodes[j * ns + i].data(), s_nodes[(j + 1) * ns + i].data());
    }
  }
  Figures fig;
  fig.build_s = Seconds(t0);
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary sum;
  const auto t1 = Clock::now();
  ceres::Solve(so, &problem, &sum);
  fig.solve_s = Seconds(t1);
  fig.iterations = static_cast<int>(sum.iterations.size()) - 1;
  fig.final_cost = sum.final_cost;
  fig.usable = sum.IsSolutionUsable();
  if (std::getenv("SMOOTHER_BENCH_REPORT") != nullptr) std::fprintf(stderr, "%s\n", sum.FullReport().c_str());
  Accuracy(run, [&](size_t k) { return SE2d::FromArray(poses[k].data()); }, &fig);
  return fig;
}

graph::SolverType g_solver = graph::SolverType::kSparseLm;
double g_function_tolerance = 0.0;

Figures RunSmoother(const sim::SimRun& run, bool covariance) {
  graph::BatchSmootherOptions o;
  o.covariance = covariance;
  o.solver = g_solver;
  if (g_function_tolerance > 0.0) o.function_tolerance = g_function_tolerance;
  // As `ofsfuse smooth` does (100 B per byte of ofs.csv, whose rows are ~30 B): the store's
  // small objects on a huge-page heap (graph/solver/huge_pages.h). The naive baseline runs
  // without it (plain Ceres as a user would call it).
  solver::ReserveHugePageHeap(3000 * run.ofs.epochs.size());
  const auto t0 = Clock::now();
  const graph::BatchSmootherResult r = graph::BatchSmoother(o).Solve(run.rig, run.ofs, run.camera);
  const double total = Seconds(t0);
  Figures fig;
  fig.solve_s = r.solver.solve_time_s;
  fig.cov_s = r.solver.covariance_time_s;
  fig.build_s = r.solver.build_time_s;
  (void)total;
  fig.iterations = r.solver.iterations;
  fig.final_cost = r.solver.final_cost;
  fig.usable = r.solver.usable && (!covariance || r.covariance_ok);
  Accuracy(run, [&](size_t k) { return r.trajectory.points[k].T_GB; }, &fig);
  return fig;
}

long RssKb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

// Runs f in a forked child; returns its figures and its peak RSS (KiB).
bool InChild(const std::function<Figures()>& f, Figures* out, long* peak_rss_kb) {
  if (std::getenv("SMOOTHER_BENCH_NOFORK") != nullptr) {  // for heaptrack / perf
    *out = f();
    *peak_rss_kb = RssKb();
    return true;
  }
  int fd[2];
  if (pipe(fd) != 0) return false;
  std::fflush(stdout);  // else the child repeats the parent's buffered lines
  const pid_t pid = fork();
  if (pid < 0) return false;
  if (pid == 0) {
    close(fd[0]);
    const Figures fig = f();
    const ssize_t w = write(fd[1], &fig, sizeof fig);
    _exit(w == static_cast<ssize_t>(sizeof fig) ? 0 : 1);
  }
  close(fd[1]);
  const ssize_t r = read(fd[0], out, sizeof *out);
  close(fd[0]);
  int status = 0;
  rusage u{};
  wait4(pid, &status, 0, &u);
  *peak_rss_kb = u.ru_maxrss;
  out->cpu_s = u.ru_utime.tv_sec + 1e-6 * u.ru_utime.tv_usec + u.ru_stime.tv_sec +
               1e-6 * u.ru_stime.tv_usec;
  return r == static_cast<ssize_t>(sizeof *out) && WIFEXITED(status) &&
         WEXITSTATUS(status) == 0;
}

void Print(const char* name, const Figures& f, long rss_kb, long base_kb) {
  std::printf(
      "%-9s build %6.2f s  solve %7.2f s  cov %6.2f s  cpu %7.2f s  iter %3d  rss %6.0f MB  "
      "rss-log %6.0f MB  rmse %5.2f mm %5.3f deg  cost %.6g%s\n",
      name, f.build_s, f.solve_s, f.cov_s, f.cpu_s, f.iterations, rss_kb / 1024.0,
      (rss_kb - base_kb) / 1024.0, f.rmse_xy_m * 1e3, f.rmse_yaw_rad * 180.0 / kPi, f.final_cost,
      f.usable ? "" : "  NOT USABLE");
  std::fflush(stdout);
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) {
  using namespace ofsfuse;
  double duration_s = 600.0;
  std::uint64_t seed = 1;
  bool naive = true, cov = true;
  for (int a = 1; a < argc; ++a) {
    const std::string s = argv[a];
    if (s == "--duration" && a + 1 < argc) {
      duration_s = std::atof(argv[++a]);
    } else if (s == "--seed" && a + 1 < argc) {
      seed = std::strtoull(argv[++a], nullptr, 10);
    } else if (s == "--no-naive") {
      naive = false;
    } else if (s == "--solver" && a + 1 < argc) {
      g_solver = graph::ParseSolverType(argv[++a]);
    } else if (s == "--function-tolerance" && a + 1 < argc) {
      g_function_tolerance = std::atof(argv[++a]);
    } else if (s == "--no-cov") {
      cov = false;
    } else {
      std::fprintf(stderr, "usage: %s [--duration S] [--seed N] [--no-naive] [--no-cov] [--solver sparse-lm|ceres] "
                   "[--function-tolerance F]\n",
                   argv[0]);
      return 2;
    }
  }
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.duration_s = duration_s;
  config.seed = seed;
  const auto t0 = std::chrono::steady_clock::now();
  const sim::SimRun run = sim::Simulate(config);
  std::printf("simulated phase2 %.0f s, seed %llu: %zu epochs x %zu sensors, %zu fixes in %.1f s\n",
              duration_s, static_cast<unsigned long long>(seed), run.ofs.epochs.size(),
              run.rig.sensors.size(), run.camera.size(), Seconds(t0));
  const long base_kb = RssKb();
  Figures f_naive, f_smoother, f_cov;
  long rss_naive = 0, rss_smoother = 0, rss_cov = 0;
  bool ok = true;
  if (naive) {
    ok &= InChild([&] { return RunNaive(run); }, &f_naive, &rss_naive);
    Print("naive", f_naive, rss_naive, base_kb);
  }
  ok &= InChild([&] { return RunSmoother(run, false); }, &f_smoother, &rss_smoother);
  Print("smoother", f_smoother, rss_smoother, base_kb);
  if (cov) {
    ok &= InChild([&] { return RunSmoother(run, true); }, &f_cov, &rss_cov);
    Print("+cov", f_cov, rss_cov, base_kb);
  }
  if (naive) {
    std::printf(
        "RATIO smoother/naive: build+solve %.3f (solve %.3f, cpu %.3f), rss-log %.3f; log in "
        "memory %.0f MB\n",
        (f_smoother.build_s + f_smoother.solve_s) / (f_naive.build_s + f_naive.solve_s),
        f_smoother.solve_s / f_naive.solve_s, f_smoother.cpu_s / f_naive.cpu_s,
        static_cast<double>(rss_smoother - base_kb) / (rss_naive - base_kb), base_kb / 1024.0);
  }
  return ok ? 0 : 1;
}
