// Hostile but well-formed inputs (issue 17, items 1, 5, 6, 7; docs/reliability.md "Hostile
// inputs"): time gaps, counts the sensor cannot produce, fixes off the table, absurd slide
// motions, flags out of range, a signal during a gapped live run. The binary is fork/exec'd
// (OFSFUSE_BINARY) as a user runs it; each test checks the exit code, the message's location,
// that the inputs are unchanged and, for the estimators, an error bound against the truth.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fmt/core.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "frontend/camera_calibration.h"
#include "io/files.h"
#include "sim/simulator.h"
#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// Starts OFSFUSE_BINARY with args, stdin /dev/null, stderr to err_path.
pid_t Start(const std::vector<std::string>& args, const std::string& err_path) {
  const pid_t pid = fork();
  if (pid == 0) {
    std::freopen("/dev/null", "r", stdin);
    std::freopen(err_path.c_str(), "w", stderr);
    std::freopen("/dev/null", "w", stdout);
    testutil::ExecOfsfuse(args);
  }
  return pid;
}

// Exit code, or -2 after timeout_s (the child is killed).
int Wait(pid_t pid, double timeout_s = 120.0) {
  int status = 0;
  const auto until = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (Clock::now() < until) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -2;
}

std::string Slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

int CountLines(const std::string& path) {
  const std::string s = Slurp(path);
  return static_cast<int>(std::count(s.begin(), s.end(), '\n'));
}

// Position error of est against truth at the same times, over truth epochs t >= t_from.
struct Err {
  double rmse = 0.0, max = 0.0;
  int n = 0;
};
Err PositionError(const Trajectory& truth, const Trajectory& est, double t_from) {
  Err e;
  size_t j = 0;
  double sum = 0.0;
  for (const TrajectoryPoint& p : est.points) {
    while (j < truth.points.size() && truth.points[j].t < p.t - 1e-9) ++j;
    if (j == truth.points.size()) break;
    if (std::abs(truth.points[j].t - p.t) > 1e-9 || p.t < t_from) continue;
    const double d = (p.T_GB.translation() - truth.points[j].T_GB.translation()).norm();
    sum += d * d;
    e.max = std::max(e.max, d);
    ++e.n;
  }
  e.rmse = e.n > 0 ? std::sqrt(sum / e.n) : 0.0;
  return e;
}

class HostileInputs : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("ofsfuse_hostile_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    sim::SimConfig config;
    config.scenario = sim::Scenario::kPhase2;
    config.duration_s = 20.0;
    config.camera_rate_hz = 1.0;
    config.seed = 3;
    run_ = sim::Simulate(config);
    io::WriteRigYaml(P("rig.yaml"), run_.rig);
    io::WriteOfsCsv(P("ofs.csv"), run_.ofs);
    io::WriteCameraCsv(P("camera.csv"), run_.camera);
    io::WriteTrajectoryCsv(P("truth.csv"), run_.truth);
    for (const char* f : {"rig.yaml", "ofs.csv", "camera.csv", "truth.csv"}) Keep(f);
  }
  // Every class (issue 17): the inputs are byte-identical afterwards and no temp file is left
  // anywhere in the scratch folder (OutputSet's temps end in .tmp).
  void TearDown() override {
    for (const auto& [name, text] : inputs_) {
      EXPECT_TRUE(Slurp(P(name)) == text) << name << " was changed by the command";
    }
    for (const fs::directory_entry& e : fs::recursive_directory_iterator(dir_)) {
      const std::string f = e.path().filename().string();
      EXPECT_FALSE(f.size() > 4 && f.compare(f.size() - 4, 4, ".tmp") == 0)
          << "temp file left: " << e.path();
    }
    fs::remove_all(dir_);
  }
  // Records an input file's bytes, checked in TearDown.
  void Keep(const std::string& name) { inputs_[name] = Slurp(P(name)); }
  std::string P(const std::string& name) const { return (dir_ / name).string(); }

  // The repro: every epoch from t = 10 s on (and every fix after 10 s) shifted by gap_s;
  // the truth is shifted the same way (the robot did not move during the gap).
  void WriteGapped(double gap_s) {
    OfsLog ofs = run_.ofs;
    for (OfsEpoch& e : ofs.epochs) {
      if (e.t >= 10.0 - 1e-9) e.t += gap_s;
    }
    std::vector<CameraFix> cam = run_.camera;
    for (CameraFix& f : cam) {
      if (f.t > 10.0) f.t += gap_s;
    }
    Trajectory truth = run_.truth;
    for (TrajectoryPoint& p : truth.points) {
      if (p.t >= 10.0 - 1e-9) p.t += gap_s;
    }
    io::WriteOfsCsv(P("gap.csv"), ofs);
    io::WriteCameraCsv(P("gapcam.csv"), cam);
    io::WriteTrajectoryCsv(P("gaptruth.csv"), truth);
    for (const char* f : {"gap.csv", "gapcam.csv", "gaptruth.csv"}) Keep(f);
  }

  // Runs a command to its end; returns the exit code and the elapsed wall time.
  int Run(const std::vector<std::string>& args, double* elapsed_s = nullptr,
          double timeout_s = 120.0) {
    const auto t0 = Clock::now();
    const int rc = Wait(Start(args, P("err.txt")), timeout_s);
    if (elapsed_s) *elapsed_s = std::chrono::duration<double>(Clock::now() - t0).count();
    return rc;
  }
  std::string Err() const { return Slurp(P("err.txt")); }
  nlohmann::json Sidecar(const std::string& out) const {
    return nlohmann::json::parse(Slurp(P(out + ".json")));
  }

  fs::path dir_;
  sim::SimRun run_;
  std::map<std::string, std::string> inputs_;
};

// Item 1: a 1000 s forward gap sent `online` into minutes of marginalization at 1.2 GB. Now
// every estimator finishes fast, writes every epoch, and stays near the truth.
TEST_F(HostileInputs, TimeGap1000sEveryEstimatorFinishesBoundedAndNearTruth) {
  WriteGapped(1000.0);
  const std::string ofs_before = Slurp(P("gap.csv"));
  const Trajectory truth = io::ReadTrajectoryCsv(P("gaptruth.csv"));
  for (const std::string cmd : {"online", "smooth", "ekf", "kf"}) {
    SCOPED_TRACE(cmd);
    const std::string out = cmd + ".csv";
    double elapsed = 0.0;
    ASSERT_EQ(Run({cmd, "--rig", P("rig.yaml"), "--ofs", P("gap.csv"), "--camera", P("gapcam.csv"),
                   "--out", P(out)},
                  &elapsed, 60.0),
              0)
        << Err();
    // ~1 s each here (Release, 2 busy cores); before the fix online did not end in 20 s.
    EXPECT_LT(elapsed, 15.0);
    const Trajectory est = io::ReadTrajectoryCsv(P(out));
    // online and smooth: every epoch; the filters start at the first epoch after the first fix.
    EXPECT_GE(est.points.size(), run_.ofs.epochs.size() - 1);
    // After 1.5 s (the first fix aligns online's dead reckoning): measured max 7.0 (smooth),
    // 14.7 (ekf), 13.8 (kf), 14.6 mm (online), RMSE 2.2-4.5 mm; without the gap the same run
    // gives 4.1 / 14.7 / 13.1 / 14.6 mm. Bounds 40 mm max, 10 mm RMSE: ~2-3x the measured, far
    // below the EKF's 424 mm before the fix.
    const ofsfuse::Err e = PositionError(truth, est, 1.5);
    EXPECT_GT(e.n, 1500);
    EXPECT_LT(e.max, 0.040) << "rmse " << e.rmse;
    EXPECT_LT(e.rmse, 0.010);
    if (cmd != "kf") {
      EXPECT_EQ(Sidecar(out)["summary"]["time_gaps"], 1);
    }
  }
  EXPECT_EQ(Slurp(P("gap.csv")), ofs_before);
}

// Item 1: a 1e6 s gap (5.6 GB and an abort before) and bias_dt_s 1e-6 (4 GB): memory is bounded
// by the data -- bias nodes exist only where epochs read them.
TEST_F(HostileInputs, HugeGapAndTinyBiasIntervalStayBoundedByTheData) {
  WriteGapped(1e6);
  for (const std::string cmd : {"online", "smooth"}) {
    SCOPED_TRACE(cmd);
    double elapsed = 0.0;
    std::vector<std::string> args = {cmd, "--rig", P("rig.yaml"), "--ofs", P("gap.csv"),
                                     "--camera", P("gapcam.csv"), "--out", P("o.csv")};
    if (cmd == "online") args.push_back("--publish-unaligned");  // every epoch, start-up too
    ASSERT_EQ(Run(args, &elapsed, 60.0),
              0)
        << Err();
    EXPECT_LT(elapsed, 15.0);
    EXPECT_EQ(CountLines(P("o.csv")), static_cast<int>(run_.ofs.epochs.size()) + 1);
  }
  {
    std::ofstream(P("tiny.yaml")) << "bias_dt_s: 1.0e-6\n";
    Keep("tiny.yaml");
    for (const std::string cmd : {"online", "smooth"}) {
      SCOPED_TRACE(cmd);
      double elapsed = 0.0;
      ASSERT_EQ(Run({cmd, "--rig", P("rig.yaml"), "--ofs", P("ofs.csv"), "--camera",
                     P("camera.csv"), "--out", P("t.csv"), "--config", P("tiny.yaml")},
                    &elapsed, 60.0),
                0)
          << Err();
      EXPECT_LT(elapsed, 15.0);  // ~1-2 s here: one bias node per epoch, not 2e7
    }
  }
}

// Item 1 / signals: SIGTERM while a gapped log is replayed ends the process within 2 s, with
// every epoch received so far written and the sidecar marking the run interrupted.
TEST_F(HostileInputs, SigtermDuringGappedOnlineRunEndsFastWithEveryReceivedEpoch) {
  WriteGapped(1000.0);
  // --rate 10: the 10 s before the gap take 1 s, the gap 100 s.
  const pid_t pid = Start({"online", "--rig", P("rig.yaml"), "--ofs", P("gap.csv"), "--camera",
                           P("gapcam.csv"), "--out", P("o.csv"), "--rate", "10",
                           "--publish-unaligned"},
                          P("err.txt"));
  ASSERT_GT(pid, 0);
  std::this_thread::sleep_for(std::chrono::milliseconds(2500));  // inside the gap
  const auto t_kill = Clock::now();
  kill(pid, SIGTERM);
  const int rc = Wait(pid, 30.0);
  const double took = std::chrono::duration<double>(Clock::now() - t_kill).count();
  ASSERT_EQ(rc, 0) << Err();
  EXPECT_LT(took, 2.0);  // measured ~0.15 s
  // Every epoch before the gap was received (rows up to t = 9.99 s); all are written, in order.
  const Trajectory out = io::ReadTrajectoryCsv(P("o.csv"));
  ASSERT_EQ(out.points.size(), 1000u);
  for (size_t k = 0; k < out.points.size(); ++k) ASSERT_EQ(out.points[k].t, run_.ofs.epochs[k].t);
  EXPECT_TRUE(Sidecar("o.csv")["summary"]["interrupted"].get<bool>());
}

// Item 5: one count of 30000 (an ADNS-3080 reports a signed byte per read) gave the KF a 5 m
// error and the EKF 0.93 m / 156 deg, exit 0. It is now left out and counted by every estimator.
TEST_F(HostileInputs, AbsurdCountIsLeftOutCountedAndHarmless) {
  OfsLog ofs = run_.ofs;
  ofs.epochs[498].readings[0].dx = 30000.0;
  io::WriteOfsCsv(P("absurd.csv"), ofs);
  Keep("absurd.csv");
  for (const std::string cmd : {"kf", "ekf", "smooth", "online"}) {
    SCOPED_TRACE(cmd);
    const std::string out = cmd + ".csv";
    ASSERT_EQ(Run({cmd, "--rig", P("rig.yaml"), "--ofs", P("absurd.csv"), "--camera",
                   P("camera.csv"), "--out", P(out)}),
              0)
        << Err();
    const nlohmann::json s = Sidecar(out)["summary"];
    EXPECT_EQ(cmd == "kf" ? s["readings_implausible"] : s["readings_out_of_range"], 1);
    // Measured max after 1.5 s: kf 13.1, ekf 14.7, smooth 4.1, online 14.6 mm -- the same as
    // the clean log to 0.1 mm. Bound 40 mm, ~3x (before: kf 5 m, ekf 0.93 m).
    const ofsfuse::Err e = PositionError(run_.truth, io::ReadTrajectoryCsv(P(out)), 1.5);
    EXPECT_LT(e.max, 0.040) << "rmse " << e.rmse;
  }
}

// Item 5: a first fix 1 m off left online 0.4-1.4 m wrong to the end of the run. The window's
// aligning fix is now provisional: the next fix contradicts it, it is removed and the window
// re-aligned. Phase 2 at its default 0.2 Hz camera, 40 s (8 fixes).
TEST_F(HostileInputs, BadFirstFixInOnlineIsDroppedWhenTheNextFixContradictsIt) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.duration_s = 40.0;
  config.seed = 3;
  const sim::SimRun r = sim::Simulate(config);
  std::vector<CameraFix> cam = r.camera;
  ASSERT_GE(cam.size(), 6u);
  cam[0].T_GB = SE2d(cam[0].T_GB.x() + 1.0, cam[0].T_GB.y(), cam[0].T_GB.yaw());
  io::WriteRigYaml(P("r.yaml"), r.rig);
  io::WriteOfsCsv(P("o.csv"), r.ofs);
  io::WriteCameraCsv(P("c.csv"), cam);
  for (const char* f : {"r.yaml", "o.csv", "c.csv"}) Keep(f);
  ASSERT_EQ(Run({"online", "--rig", P("r.yaml"), "--ofs", P("o.csv"), "--camera", P("c.csv"),
                 "--out", P("out.csv"), "--final-out", P("final.csv"), "--publish-unaligned"}),
            0)
      << Err();
  EXPECT_EQ(Sidecar("out.csv")["summary"]["fixes_rejected_first"], 1);
  // From 0.5 s after the second fix (~5 s) on: measured max 20.8 mm published, 5.2 mm final
  // (seed 3; before the fix 0.8-0.95 m at 5-20 s). Bound 50 mm: ~2.4x the published.
  const double t2 = cam[1].t + 0.5;
  for (const char* f : {"out.csv", "final.csv"}) {
    SCOPED_TRACE(f);
    const ofsfuse::Err e = PositionError(r.truth, io::ReadTrajectoryCsv(P(f)), t2);
    EXPECT_GT(e.n, 3000);
    EXPECT_LT(e.max, 0.050) << "rmse " << e.rmse;
  }
  // The batch smoother (an end fix contradicted by the OFS motion to its neighbour is left out
  // before the solve; before: 10 good fixes gated, max 1 m) and the EKF (re-initialised at the
  // second fix; before: at the fourth). Measured max from t2: smooth 9.1 mm, ekf 22.0 mm
  // (bound 50 mm: ~2.3x the larger).
  for (const std::string cmd : {"smooth", "ekf"}) {
    SCOPED_TRACE(cmd);
    ASSERT_EQ(Run({cmd, "--rig", P("r.yaml"), "--ofs", P("o.csv"), "--camera", P("c.csv"),
                   "--out", P(cmd + ".csv")}),
              0)
        << Err();
    const ofsfuse::Err e = PositionError(r.truth, io::ReadTrajectoryCsv(P(cmd + ".csv")), t2);
    EXPECT_GT(e.n, 3000);
    EXPECT_LT(e.max, 0.050) << "rmse " << e.rmse;
  }
}

// Item 5: a fix with x = 1e300 made smooth exit 1 "Ceres returned no usable solution" with no
// location. The camera reader now stops with exit 2 at file:line:column; nothing is written.
TEST_F(HostileInputs, FixOffTheTableIsExit2AtFileLineColumn) {
  std::string cam = Slurp(P("camera.csv"));
  // Line 5 = the 4th fix; its x is the second field.
  std::vector<std::string> lines;
  std::istringstream in(cam);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  const size_t c1 = lines[4].find(','), c2 = lines[4].find(',', c1 + 1);
  lines[4] = lines[4].substr(0, c1 + 1) + "1e300" + lines[4].substr(c2);
  std::string bad;
  for (const std::string& l : lines) bad += l + "\n";
  std::ofstream(P("bad.csv")) << bad;
  Keep("bad.csv");
  for (const std::string cmd : {"smooth", "ekf", "kf"}) {
    SCOPED_TRACE(cmd);
    EXPECT_EQ(Run({cmd, "--rig", P("rig.yaml"), "--ofs", P("ofs.csv"), "--camera", P("bad.csv"),
                   "--out", P("x.csv")}),
              2);
    EXPECT_NE(Err().find("bad.csv:5:" + std::to_string(c1 + 2) + ": field 'x'"),
              std::string::npos)
        << Err();
    EXPECT_FALSE(fs::exists(P("x.csv")));
  }
  EXPECT_EQ(Slurp(P("bad.csv")), bad);
}

// Item 6: motions.csv with dy = 1e155 crashed calibrate-ofs --method slides (SIGSEGV in the SVD).
TEST_F(HostileInputs, AbsurdSlideMotionIsExit2NotACrash) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase1;
  config.seed = 2;
  const sim::SimRun p1 = sim::Simulate(config);
  io::WriteRigYaml(P("p1rig.yaml"), p1.rig);
  io::WriteOfsCsv(P("p1ofs.csv"), p1.ofs);
  std::ofstream(P("motions.csv")) << "t_start,t_end,dx,dy,dyaw\n3,11,0,0.2,0\n14,22,0,1e155,0\n";
  for (const char* f : {"p1rig.yaml", "p1ofs.csv", "motions.csv"}) Keep(f);
  EXPECT_EQ(Run({"calibrate-ofs", "--method", "slides", "--rig-guess", P("p1rig.yaml"), "--ofs",
                 P("p1ofs.csv"), "--motions", P("motions.csv"), "--out", P("r.yaml")}),
            2);
  EXPECT_NE(Err().find("motions.csv:3:9: field 'dy'"), std::string::npos) << Err();
  EXPECT_FALSE(fs::exists(P("r.yaml")));
}

// Item 7: numeric flags out of range are exit 2 naming the flag, before any output is opened.
TEST_F(HostileInputs, FlagsOutOfRangeAreExit2NamingTheFlag) {
  const std::string rig = P("rig.yaml"), ofs = P("ofs.csv"), cam = P("camera.csv");
  const std::string out = P("o.csv");
  struct Case {
    std::vector<std::string> args;
    std::string flag;
  };
  const std::vector<Case> cases = {
      {{"simulate", "--scenario", "phase2", "--out", P("sim"), "--duration", "-5"}, "--duration"},
      {{"simulate", "--scenario", "phase2", "--out", P("sim"), "--ofs-rate", "0"}, "--ofs-rate"},
      {{"simulate", "--scenario", "phase2", "--out", P("sim"), "--camera-rate", "-1"},
       "--camera-rate"},
      {{"simulate", "--scenario", "phase2", "--out", P("sim"), "--camera-outliers", "1.5"},
       "--camera-outliers"},
      {{"drift", "--rig", rig, "--ofs", ofs, "--camera", cam, "--out", P("d"), "--guard", "-1"},
       "--guard"},
      {{"drift", "--rig", rig, "--ofs", ofs, "--camera", cam, "--out", P("d"), "--intervals",
        "1,0,3"},
       "--intervals"},
      {{"evaluate", "--truth", P("truth.csv"), "--est", P("truth.csv"), "--rpe-segment-m", "0"},
       "--rpe-segment-m"},
      {{"online", "--rig", rig, "--ofs", ofs, "--out", out, "--udp", "localhost:99999"}, "--udp"},
      {{"online", "--rig", rig, "--ofs", ofs, "--out", out, "--camera", "udp:localhost:0"},
       "--camera udp:"},
      {{"online", "--rig", rig, "--ofs", ofs, "--out", out, "--window", "-3"}, "--window"},
      {{"online", "--rig", rig, "--ofs", ofs, "--out", out, "--solve-rate", "-1"}, "--solve-rate"},
      // NaN passes CLI11's Range (it compares with < and >): every FLOAT flag refuses nan and
      // inf (apps/main.cc). `--duration nan` ran a default 120 s simulation with exit 0.
      {{"simulate", "--scenario", "phase2", "--out", P("sim"), "--duration", "nan"},
       "--duration: expected a finite number"},
      {{"ekf", "--rig", rig, "--ofs", ofs, "--camera", cam, "--out", out, "--gate-chi2", "inf"},
       "--gate-chi2: expected a finite number"},
      // Flags that had no range (a negative corner sigma or tilt, q <= 0 gave an exit-1 failure
      // at the writer, folds 1 was accepted).
      {{"detect", "--intrinsics", P("none.yaml"), "--markers", P("none.yaml"), "--frames",
        P("none.csv"), "--out", out, "--corner-sigma", "-1"},
       "--corner-sigma"},
      {{"detect", "--intrinsics", P("none.yaml"), "--markers", P("none.yaml"), "--frames",
        P("none.csv"), "--out", out, "--max-tilt-deg", "-1"},
       "--max-tilt-deg"},
      {{"kf", "--rig", rig, "--ofs", ofs, "--camera", cam, "--out", out, "--q-pos", "-1"},
       "--q-pos"},
      {{"ekf", "--rig", rig, "--ofs", ofs, "--camera", cam, "--out", out, "--min-squal", "-5"},
       "--min-squal"},
      {{"run", dir_.string(), "--out", P("d"), "--folds", "1"}, "--folds"},
      {{"simulate", "--scenario", "phase2", "--out", P("sim"), "--robots", "2",
        "--survey-sigma-xy", "-0.003"},
       "--survey-sigma-xy"},
      // The options registry's ranges (graph/smoother_options.cc), through --set and a config.
      {{"smooth", "--rig", rig, "--ofs", ofs, "--camera", cam, "--out", out, "--set",
        "squal_min=-5"},
       "squal_min must be in [0, 256]"},
      {{"online", "--rig", rig, "--ofs", ofs, "--out", out, "--set", "num_threads=1000"},
       "num_threads must be in [1, 256]"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.flag);
    EXPECT_EQ(Run(c.args), 2);
    EXPECT_NE(Err().find(c.flag), std::string::npos) << Err();
    EXPECT_FALSE(fs::exists(out));
    EXPECT_FALSE(fs::exists(P("sim")));
    EXPECT_FALSE(fs::exists(P("d")));
  }
}

// Item 7: two rig sensors with the same name are exit 2 at the second name's line.
TEST_F(HostileInputs, DuplicateRigSensorNameIsExit2) {
  std::string rig = Slurp(P("rig.yaml"));
  const size_t at = rig.find("name: ofs1");
  ASSERT_NE(at, std::string::npos);
  rig.replace(at, 10, "name: ofs0");
  std::ofstream(P("dup.yaml")) << rig;
  Keep("dup.yaml");
  EXPECT_EQ(Run({"smooth", "--rig", P("dup.yaml"), "--ofs", P("ofs.csv"), "--camera",
                 P("camera.csv"), "--out", P("o.csv")}),
            2);
  EXPECT_NE(Err().find("dup.yaml:"), std::string::npos) << Err();
  EXPECT_NE(Err().find("duplicate"), std::string::npos) << Err();
  EXPECT_FALSE(fs::exists(P("o.csv")));
}

// Item 6-7 (session 9): a rig scale of 1e200 m per count (a unit slip gone wild) crashed
// `calibrate-ofs --method self` (SIGSEGV), gave smooth and ekf exit 0 with every reading out of
// range and kf exit 1 at its writer. Now the rig reader refuses it at its line: exit 2 for
// every command, nothing written.
TEST_F(HostileInputs, AbsurdRigScaleIsExit2AtItsLineForEveryCommand) {
  std::string rig = Slurp(P("rig.yaml"));
  const size_t at = rig.find("scale: ");
  ASSERT_NE(at, std::string::npos);
  const size_t end = rig.find_first_of(" \n", at + 7);
  rig.replace(at + 7, end - at - 7, "1e200");
  std::ofstream(P("big.yaml")) << rig;
  Keep("big.yaml");
  const int line = 1 + static_cast<int>(std::count(rig.begin(), rig.begin() + at, '\n'));
  const int column = static_cast<int>(at - rig.rfind('\n', at)) + 7;
  const std::string where = fmt::format("big.yaml:{}:{}: sensors[0].scale: expected 1e-09 .. 0.1 "
                                        "m per count",
                                        line, column);
  const std::vector<std::string> in = {"--ofs", P("ofs.csv"), "--camera", P("camera.csv")};
  for (const std::string cmd : {"smooth", "ekf", "kf", "online", "calibrate-ofs"}) {
    SCOPED_TRACE(cmd);
    std::vector<std::string> args = {cmd, cmd == "calibrate-ofs" ? "--rig-guess" : "--rig",
                                     P("big.yaml")};
    if (cmd == "calibrate-ofs") args.insert(args.begin() + 1, {"--method", "self"});
    args.insert(args.end(), in.begin(), in.end());
    args.insert(args.end(), {"--out", P("o.out")});
    EXPECT_EQ(Run(args), 2);
    EXPECT_NE(Err().find(where), std::string::npos) << Err();
    EXPECT_FALSE(fs::exists(P("o.out")));
  }
}

// Items 6-7 (session 9): a guess at the edge of the scale range (0.1 m per count, 200x the
// rig's) left nothing identifiable; the second identifiability check then read an empty matrix
// (SIGSEGV). Now a failed self-calibration: exit 1, the reason on stderr, nothing written.
TEST_F(HostileInputs, SelfCalibrationWithNothingIdentifiableExits1NotACrash) {
  std::string rig = Slurp(P("rig.yaml"));
  for (size_t at = rig.find("scale: "); at != std::string::npos; at = rig.find("scale: ", at + 1)) {
    rig.replace(at + 7, rig.find_first_of(" \n", at + 7) - at - 7, "0.1");
  }
  std::ofstream(P("far.yaml")) << rig;
  Keep("far.yaml");
  EXPECT_EQ(Run({"calibrate-ofs", "--method", "self", "--rig-guess", P("far.yaml"), "--ofs",
                 P("ofs.csv"), "--camera", P("camera.csv"), "--out", P("cal.yaml")}),
            1)
      << Err();
  EXPECT_NE(Err().find("self-calibration failed (no usable solution)"), std::string::npos)
      << Err();
  EXPECT_FALSE(fs::exists(P("cal.yaml")));
}

// Item 7: a run folder whose camera.csv is a header only said "the truth trajectory is empty".
TEST_F(HostileInputs, RunFolderWithHeaderOnlyCameraNamesTheCameraFile) {
  fs::create_directories(P("run"));
  for (const char* f : {"rig.yaml", "ofs.csv", "truth.csv"}) fs::copy_file(P(f), P("run/") + f);
  std::ofstream(P("run/camera.csv")) << "t,x,y,yaw\n";
  for (const char* f : {"run/rig.yaml", "run/ofs.csv", "run/truth.csv", "run/camera.csv"}) Keep(f);
  EXPECT_EQ(Run({"run", P("run"), "--no-report"}), 2);
  EXPECT_NE(Err().find("camera.csv:2:1: expected at least one camera fix"), std::string::npos)
      << Err();
}


// Item 7, several robots (session 9): a multi-robot run folder (rig_<robot>.yaml, ofs_<robot>.csv,
// camera.csv with a robot column) whose camera.csv anchors no robot, or not every robot, gave
// exit 0 with every robot's poses (and relative.csv) its prior's: the header-only camera.csv
// without camera_frames.csv ran "2 robots, 0 fixes"; one robot's rows removed wrote a
// relative pose 0.14 m long for robots 0.78 m apart. A robot not in the folder named no column.
// A 10 MB robot name with a NUL byte is cut and escaped.
TEST_F(HostileInputs, MultiRobotFolderThatAnchorsNoRobotOrNotEveryRobotIsExit2) {
  const std::string mr = P("mr");
  ASSERT_EQ(Run({"simulate", "--scenario", "phase2", "--seed", "1", "--robots", "2", "--duration",
                 "5", "--camera-rate", "1", "--out", mr, "--quiet"}),
            0)
      << Err();
  const std::string cam = Slurp(P("mr/camera.csv"));
  const std::string header = cam.substr(0, cam.find('\n') + 1);
  fs::remove(P("mr/camera_frames.csv"));  // the frames' rows must match the fixes otherwise
  auto run_folder = [&](const std::string& camera_text) {
    testutil::Put(P("mr/camera.csv"), camera_text);
    for (const fs::directory_entry& e : fs::directory_iterator(P("mr"))) {
      if (e.is_regular_file()) Keep("mr/" + e.path().filename().string());
    }
    const int rc = Run({"run", mr, "--no-report", "--quiet"});
    EXPECT_EQ(fs::exists(P("mr/out/relative.csv")), rc == 0);  // nothing written on exit 2
    return rc;
  };
  // Header only.
  EXPECT_EQ(run_folder(header), 2);
  EXPECT_NE(Err().find("mr/camera.csv:2:1: expected at least one camera fix"), std::string::npos)
      << Err();
  // Robot r1's rows removed: r0 is fixed, r1 is anchored by nothing.
  std::string r0_only = header;
  std::istringstream rows(cam.substr(header.size()));
  for (std::string row; std::getline(rows, row);) {
    if (row.size() > 3 && row.compare(row.size() - 3, 3, ",r0") == 0) r0_only += row + "\n";
  }
  EXPECT_EQ(run_folder(r0_only), 2);
  EXPECT_NE(Err().find("mr/camera.csv: robot 'r1' has no fix inside"), std::string::npos) << Err();
  EXPECT_NE(Err().find("ofs_r1.csv"), std::string::npos) << Err();
  // A robot that is not the folder's, at its row's robot field (line 3: the second row).
  std::string r9 = cam;
  const size_t row3 = r9.find('\n', header.size()) + 1;
  const size_t comma = r9.rfind(',', r9.find('\n', row3));
  r9.replace(comma + 1, 2, "r9");
  EXPECT_EQ(run_folder(r9), 2);
  EXPECT_NE(Err().find(fmt::format("mr/camera.csv:3:{}: field 'robot': expected a robot of the run "
                                   "(r0, r1",
                                   comma - row3 + 2)),
            std::string::npos)
      << Err();
  // A 10 MB robot name with a NUL byte: the echo is cut, its length stated, the NUL escaped.
  std::string huge = cam;
  huge.replace(comma + 1, 2, "r1" + std::string(1, '\0') + std::string(10'000'000, 'x'));
  EXPECT_EQ(run_folder(huge), 2);
  EXPECT_LT(Err().size(), 1000u);
  EXPECT_NE(Err().find(fmt::format("mr/camera.csv:3:{}: field 'robot'", comma - row3 + 2)),
            std::string::npos)
      << Err().substr(0, 400);
  EXPECT_NE(Err().find("r1\\0xxx"), std::string::npos) << Err().substr(0, 400);
  EXPECT_NE(Err().find("(10000003 characters)"), std::string::npos) << Err().substr(0, 400);
  // The unchanged folder still runs (the checks refuse only what anchors no robot).
  EXPECT_EQ(run_folder(cam), 0) << Err();
  fs::remove_all(P("mr/out"));
}

// Several robots in markers.yaml: `detect --frames` handles them (camera.csv with a robot
// column, tests/pipeline/multi_robot_detect_test.cc); a robot named twice is exit 2 at its line
// before any frame is read; `detect --live` and `online --camera live:` refuse `robots` naming
// the file, now before --out is truncated (before: --out was cut to its header line, exit 2).
TEST_F(HostileInputs, MultiRobotMarkersAreRefusedByLiveDetectionBeforeAnyOutputIsTouched) {
  frontend::CameraIntrinsics k;
  k.K = cv::Matx33d(900, 0, 640, 0, 900, 360, 0, 0, 1);
  k.width = 1280;
  k.height = 720;
  testutil::Put(P("camera.yaml"), frontend::CameraYamlText(k));
  const std::string markers =
      "family: tag36h11\n"
      "tags:\n"
      "  - {id: 0, size: 0.08, frame: ground, pose: [-0.7, -0.4, 0, 0]}\n"
      "robots:\n"
      "  r0:\n"
      "    tags:\n"
      "      - {id: 10, size: 0.05, frame: body, pose: [0, 0, 0.1, 0]}\n"
      "  r1:\n"
      "    tags:\n"
      "      - {id: 11, size: 0.05, frame: body, pose: [0, 0, 0.1, 0]}\n";
  testutil::Put(P("markers.yaml"), markers);
  std::string dup = markers;
  dup.replace(dup.rfind("  r1:"), 5, "  r0:");
  testutil::Put(P("dup.yaml"), dup);
  testutil::Put(P("frames.csv"), "t,file\n0.0,none.png\n");
  testutil::Put(P("old.csv"), "t,x,y,yaw\n1,2,3,0\n");  // a previous output: must survive
  for (const char* f : {"camera.yaml", "markers.yaml", "dup.yaml", "frames.csv", "old.csv"}) Keep(f);
  EXPECT_EQ(Run({"detect", "--intrinsics", P("camera.yaml"), "--markers", P("dup.yaml"),
                 "--frames", P("frames.csv"), "--out", P("old.csv")}),
            2);
  EXPECT_NE(Err().find("dup.yaml:8:3: duplicate robot 'r0'"), std::string::npos) << Err();
  EXPECT_EQ(Run({"detect", "--intrinsics", P("camera.yaml"), "--markers", P("markers.yaml"),
                 "--live", P("frames.csv"), "--rate", "max", "--out", P("old.csv")}),
            2);
  EXPECT_NE(Err().find("markers.yaml: `robots` (several robots) is not supported live"),
            std::string::npos)
      << Err();
  EXPECT_EQ(Run({"online", "--rig", P("rig.yaml"), "--ofs", P("ofs.csv"), "--camera",
                 "live:" + P("frames.csv"), "--intrinsics", P("camera.yaml"), "--markers",
                 P("markers.yaml"), "--rate", "10", "--out", P("old.csv")}),
            2);
  EXPECT_NE(Err().find("markers.yaml: `robots` (several robots) is not supported live"),
            std::string::npos)
      << Err();
  EXPECT_FALSE(fs::exists(P("old.csv.json")));
}

// Item 2-3 (session 9): a directory at an output path was refused only at the commit, after
// the whole computation, by smooth, kf, ekf and calibrate-ofs (`error: D: is a directory`, no
// flag), and online failed with exit 1 "cannot open for writing" after truncating its other
// outputs; a file given for drift's, simulate's or run's output folder was exit 1 (simulate,
// run: "cannot create") or a late error (a folder under a file stays exit 1, unwritable, as
// OfsfuseCli's contract tests have it). Every command now refuses both before any input is
// read: exit 2 naming the command and the flag.
TEST_F(HostileInputs, AnOutputOfTheWrongKindIsRefusedBeforeAnyWork) {
  fs::create_directories(P("dir"));
  testutil::Put(P("file"), "keep\n");
  Keep("file");
  const std::vector<std::string> est = {"--rig", P("rig.yaml"), "--ofs", P("ofs.csv"),
                                        "--camera", P("camera.csv")};
  auto with = [&](std::vector<std::string> head, std::vector<std::string> tail) {
    head.insert(head.end(), tail.begin(), tail.end());
    return head;
  };
  struct Case {
    std::vector<std::string> args;
    std::string message;
  };
  const std::string d = P("dir"), f = P("file");
  const std::vector<Case> cases = {
      {with(with({"smooth"}, est), {"--out", d}), "smooth: --out '" + d + "' is a directory"},
      {with(with({"smooth"}, est), {"--out", P("o.csv"), "--tum", d}),
       "smooth: --tum '" + d + "' is a directory"},
      {with(with({"kf"}, est), {"--out", d}), "kf: --out '" + d + "' is a directory"},
      {with(with({"ekf"}, est), {"--out", d}), "ekf: --out '" + d + "' is a directory"},
      {with(with({"ekf", "--map"}, est), {"--out", d}), "ekf --map: --out '" + d + "' is a directory"},
      {with(with({"online"}, est), {"--out", d}), "online: --out '" + d + "' is a directory"},
      {with(with({"online"}, est), {"--out", P("o.csv"), "--final-out", d}),
       "online: --final-out '" + d + "' is a directory"},
      {{"calibrate-ofs", "--method", "self", "--rig-guess", P("rig.yaml"), "--ofs", P("ofs.csv"),
        "--camera", P("camera.csv"), "--out", d},
       "calibrate-ofs: --out '" + d + "' is a directory"},
      {with(with({"drift"}, est), {"--out", f}), "drift: --out '" + f + "' is not a directory"},
      {{"simulate", "--scenario", "phase1", "--out", f},
       "simulate: --out '" + f + "' is not a directory"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.args[0] + " " + c.message);
    double elapsed = 0.0;
    EXPECT_EQ(Run(c.args, &elapsed), 2);
    EXPECT_NE(Err().find(c.message), std::string::npos) << Err();
    EXPECT_FALSE(fs::exists(P("o.csv")));
    EXPECT_TRUE(fs::is_empty(P("dir")));
  }
  // run: a file for --out (one robot).
  fs::create_directories(P("run"));
  for (const char* name : {"rig.yaml", "ofs.csv", "camera.csv"}) {
    fs::copy_file(P(name), P("run/") + name);
    Keep(std::string("run/") + name);
  }
  EXPECT_EQ(Run({"run", P("run"), "--out", f, "--no-report"}), 2);
  EXPECT_NE(Err().find("run: --out '" + f + "' is not a directory"), std::string::npos) << Err();
}


// Items 1 and 5 on a multi-robot folder (session 9): a 1000 s gap in every robot's log (the
// issue's repro: rows from t = 10 s on shifted, camera.csv, camera_frames.csv and the truth the
// same way) and one count of 30000 in robot r1's log. The joint smoother uses the same builder
// rules as one robot, but nothing said what it left out: now a warning per robot and the counts
// in traj_<robot>.csv.json; bounded in time and near the truth.
TEST_F(HostileInputs, MultiRobotGapAndAbsurdCountAreLeftOutCountedAndBounded) {
  const std::string mr = P("mr");
  ASSERT_EQ(Run({"simulate", "--scenario", "phase2", "--seed", "1", "--robots", "2", "--duration",
                 "20", "--out", mr, "--quiet"}),
            0)
      << Err();
  auto shift = [&](const std::string& name) {
    std::istringstream in(Slurp(P("mr/" + name)));
    std::string out, line;
    std::getline(in, line);
    out += line + "\n";
    while (std::getline(in, line)) {
      const size_t comma = line.find(',');
      const double t = std::stod(line.substr(0, comma));
      out += (t >= 10.0 ? fmt::format("{:.17g}", t + 1000.0) + line.substr(comma) : line) + "\n";
    }
    testutil::Put(P("mr/" + name), out);
  };
  for (const char* f : {"ofs_r0.csv", "ofs_r1.csv", "truth_r0.csv", "truth_r1.csv", "camera.csv",
                        "camera_frames.csv"}) {
    shift(f);
  }
  std::string ofs = Slurp(P("mr/ofs_r1.csv"));
  size_t row = 0;
  for (int k = 0; k < 500; ++k) row = ofs.find('\n', row) + 1;  // line 501, t = 5 s
  const size_t dx0 = ofs.find(',', row) + 1;
  ofs.replace(dx0, ofs.find(',', dx0) - dx0, "30000");
  testutil::Put(P("mr/ofs_r1.csv"), ofs);
  for (const fs::directory_entry& e : fs::directory_iterator(P("mr"))) {
    if (e.is_regular_file()) Keep("mr/" + e.path().filename().string());
  }
  double elapsed = 0.0;
  ASSERT_EQ(Run({"run", mr, "--no-report", "--quiet"}, &elapsed, 60.0), 0) << Err();
  EXPECT_LT(elapsed, 15.0);  // measured 1.3 s (100 MB), as without the gap
  EXPECT_NE(Err().find("warning: robot r1 (" + mr + "/ofs_r1.csv): 1 readings beyond the "
                       "sensor's range"),
            std::string::npos)
      << Err();
  EXPECT_NE(Err().find("warning: robot r0 (" + mr + "/ofs_r0.csv): 1 time gaps"), std::string::npos)
      << Err();
  const nlohmann::json r0 = nlohmann::json::parse(Slurp(P("mr/out/traj_r0.csv.json")))["summary"];
  const nlohmann::json r1 = nlohmann::json::parse(Slurp(P("mr/out/traj_r1.csv.json")))["summary"];
  EXPECT_EQ(r0["time_gaps"], 1);
  EXPECT_EQ(r1["time_gaps"], 1);
  EXPECT_EQ(r0["readings_out_of_range"], 0);
  EXPECT_EQ(r1["readings_out_of_range"], 1);
  EXPECT_EQ(r1["readings_across_gap"], 3);  // the 3 sensors' readings of the gap's interval
  // Every epoch written; the joint error against the shifted truth: measured 5.1 / 3.5 mm RMSE
  // (4.7 / 2.8 mm on the same folder without the faults); bound 10 mm, 2x the measured.
  EXPECT_EQ(r0["epochs"], 2001);
  const nlohmann::json m = nlohmann::json::parse(Slurp(P("mr/out/metrics.json")));
  ASSERT_EQ(m["robots"].size(), 2u);
  for (const nlohmann::json& r : m["robots"]) {
    EXPECT_LT(r["absolute_rmse_xy_mm"].get<double>(), 10.0) << r.dump();
  }
}

}  // namespace
}  // namespace ofsfuse
