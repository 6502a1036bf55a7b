// A run repeats bit for bit (issue 13): the store orders every loop and sum by id, never by
// address. Checked in one process with the allocator's state changed between runs (so any
// pointer-keyed order would change), with 1 and 2 threads, and through the CLI (two processes,
// byte-identical files). CI also compares the gcc Release and the clang ASan builds' outputs
// (scripts/repeat_check.sh).
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "graph/batch_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "io/files.h"
#include "tests/cli_test_util.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

namespace fs = std::filesystem;

sim::SimRun MakeRun(double duration_s, bool outliers) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.duration_s = duration_s;
  config.seed = 3;
  sim::SimRun run = sim::Simulate(config);
  if (outliers) {  // two gross outliers: the gate and the robust loss take part
    run.camera[3].T_GB = SE2d(run.camera[3].T_GB.x() + 0.08, run.camera[3].T_GB.y(), 0.1);
    run.camera[6].T_GB = SE2d(run.camera[6].T_GB.x(), run.camera[6].T_GB.y() - 0.05, 0.0);
  }
  return run;
}

// Every double of the trajectory, bit patterns.
std::vector<std::uint64_t> Bits(const Trajectory& t) {
  std::vector<std::uint64_t> out;
  auto push = [&](double v) {
    std::uint64_t u;
    std::memcpy(&u, &v, sizeof u);
    out.push_back(u);
  };
  for (const TrajectoryPoint& p : t.points) {
    push(p.t);
    push(p.T_GB.x());
    push(p.T_GB.y());
    push(p.T_GB.yaw());
    for (int i = 0; i < 9; ++i) push(p.cov(i));
    for (int i = 0; i < 3; ++i) push(p.vel_B(i));
  }
  return out;
}

// Allocations of odd sizes left alive, so the next run's blocks land at other addresses.
std::vector<std::unique_ptr<char[]>> Disturb(int n) {
  std::vector<std::unique_ptr<char[]>> keep;
  for (int i = 0; i < n; ++i) keep.emplace_back(new char[24 + 40 * (i % 7)]);
  return keep;
}

TEST(Determinism, BatchSmootherRepeatsBitForBitAcrossAllocationsAndThreads) {
  const sim::SimRun run = MakeRun(40.0, true);
  BatchSmootherOptions o;
  o.covariance = true;
  const BatchSmootherResult a = BatchSmoother(o).Solve(run.rig, run.ofs, run.camera);
  const auto junk = Disturb(5000);
  o.num_threads = 1;
  const BatchSmootherResult b = BatchSmoother(o).Solve(run.rig, run.ofs, run.camera);
  ASSERT_TRUE(a.covariance_ok && b.covariance_ok);
  EXPECT_GT(a.camera_outliers, 0);  // the robust path is exercised
  EXPECT_TRUE(Bits(a.trajectory) == Bits(b.trajectory));
  EXPECT_EQ(a.solver.final_cost, b.solver.final_cost);
  ASSERT_EQ(a.bias.size(), b.bias.size());
  for (size_t j = 0; j < a.bias.size(); ++j) {
    EXPECT_EQ(std::memcmp(a.bias[j].s.data(), b.bias[j].s.data(), 2 * sizeof(double)), 0);
    EXPECT_EQ(std::memcmp(a.bias[j].sd.data(), b.bias[j].sd.data(), 4 * sizeof(double)), 0);
  }
}

Trajectory RunWindow(const sim::SimRun& run) {
  SlidingWindowOptions o;
  o.window_s = 5.0;
  SlidingWindowSmoother s(run.rig, o);
  Trajectory out;
  size_t f = 0;
  for (const OfsEpoch& e : run.ofs.epochs) {
    out.points.push_back(s.AddEpoch(e));
    for (; f < run.camera.size() && run.camera[f].t <= e.t; ++f) s.AddFix(run.camera[f]);
    if (s.SolveDue()) s.Solve();
    for (const TrajectoryPoint& p : s.TakeFinal()) out.points.push_back(p);
  }
  s.Finish();
  for (const TrajectoryPoint& p : s.TakeFinal()) out.points.push_back(p);
  return out;
}

TEST(Determinism, WindowRepeatsBitForBitAcrossAllocations) {
  const sim::SimRun run = MakeRun(25.0, true);
  const Trajectory a = RunWindow(run);
  const auto junk = Disturb(7000);
  const Trajectory b = RunWindow(run);
  ASSERT_GT(a.points.size(), 2 * run.ofs.epochs.size() - 10);  // published + final
  EXPECT_TRUE(Bits(a) == Bits(b));
}

std::string Slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

int Sh(const std::string& cmd) { return testutil::Sh(cmd); }  // tests/cli_test_util.h

TEST(Determinism, CliOutputsAreByteIdenticalOverTwoProcesses) {
  const fs::path dir =
      fs::temp_directory_path() / ("ofsfuse_determinism_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const sim::SimRun run = MakeRun(30.0, true);
  io::WriteRigYaml((dir / "rig.yaml").string(), run.rig);
  io::WriteOfsCsv((dir / "ofs.csv").string(), run.ofs);
  io::WriteCameraCsv((dir / "camera.csv").string(), run.camera);
  const std::string bin = OFSFUSE_BINARY;
  const std::string in = " --rig " + (dir / "rig.yaml").string() + " --ofs " +
                         (dir / "ofs.csv").string() + " --camera " + (dir / "camera.csv").string();
  for (const char* tag : {"a", "b"}) {
    const std::string t = tag;
    ASSERT_EQ(Sh(bin + " smooth" + in + " --covariance --quiet --out " +
                 (dir / ("s" + t + ".csv")).string() + " --bias-out " +
                 (dir / ("b" + t + ".csv")).string()),
              0);
    ASSERT_EQ(Sh(bin + " online" + in + " --deterministic --window 5 --out " +
                 (dir / ("o" + t + ".csv")).string() + " --final-out " +
                 (dir / ("f" + t + ".csv")).string()),
              0);
  }
  for (const char* name : {"s", "b", "o", "f"}) {
    const std::string a = Slurp(dir / (std::string(name) + "a.csv"));
    const std::string b = Slurp(dir / (std::string(name) + "b.csv"));
    EXPECT_GT(a.size(), 1000u) << name;
    EXPECT_TRUE(a == b) << name << "a.csv and " << name << "b.csv differ";
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::graph
