#include "pipeline/online_session.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "io/files.h"
#include "pipeline/online_estimator.h"
#include "sim/simulator.h"

namespace ofsfuse::pipeline {
namespace {

namespace fs = std::filesystem;

constexpr int kFailAt = 12;  // the 13th solve throws: ~10 s into the run, past the 5 s window

void InjectedFault(int solve_index) {
  if (solve_index == kFailAt) {
    throw std::runtime_error("injected fault in solve " + std::to_string(solve_index));
  }
}

class OnlineSession : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           ("ofsfuse_online_session_" + std::string(info->name()) + "_" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    sim::SimConfig c;
    c.scenario = sim::Scenario::kPhase2;
    c.duration_s = 30.0;
    c.seed = 4;
    const sim::SimRun run = sim::Simulate(c);
    rig_ = run.rig;
    io::WriteRigYaml(P("rig.yaml"), run.rig);
    io::WriteOfsCsv(P("ofs.csv"), run.ofs);
    io::WriteCameraCsv(P("camera.csv"), run.camera);
    ofs_ = io::ReadOfsCsv(P("ofs.csv"));  // what the session reads
    camera_ = io::ReadCameraCsv(P("camera.csv"));
    config_.rig = P("rig.yaml");
    config_.ofs = P("ofs.csv");
    config_.camera = P("camera.csv");
    config_.out = P("out.csv");
    config_.final_out = P("final.csv");
    config_.window_s = 5.0;
    config_.before_solve = InjectedFault;
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string P(const std::string& name) const { return (dir_ / name).string(); }

  // The synchronous estimator fed as the session feeds it, with the same fault: the epochs
  // given until the failure and the final estimates produced before it.
  void Expected(size_t* given, size_t* final) const {
    graph::SlidingWindowOptions o;
    o.window_s = config_.window_s;
    o.solve_rate_hz = config_.solve_rate_hz;
    o.max_iterations_per_solve = config_.max_iterations_per_solve;
    OnlineEstimator est(rig_, o, false, InjectedFault);
    *given = *final = 0;
    size_t next_fix = 0;
    try {
      for (const OfsEpoch& e : ofs_.epochs) {
        while (next_fix < camera_.size() && camera_[next_fix].t <= e.t) {
          est.AddFix(camera_[next_fix++]);
        }
        ++*given;
        est.AddEpoch(e);
        est.AfterPublish();
        *final += est.TakeFinal().size();
      }
      est.Finish();
    } catch (const SolverError&) {
    }
    *final += est.TakeFinal().size();
  }

  // Runs the session; returns its exit code, stderr in *err.
  int Run(std::string* err) {
    ::testing::internal::CaptureStderr();
    config_.publish_unaligned = true;  // every epoch, as the estimator counts them
    const int code = RunOnline(config_);
    *err = ::testing::internal::GetCapturedStderr();
    return code;
  }

  // The rows of path are the first epochs of the log, in order, once each; returns their count.
  size_t CheckPrefix(const std::string& path) const {
    const Trajectory traj = io::ReadTrajectoryCsv(path);
    EXPECT_LE(traj.points.size(), ofs_.epochs.size());
    for (size_t k = 0; k < traj.points.size() && k < ofs_.epochs.size(); ++k) {
      EXPECT_EQ(traj.points[k].t, ofs_.epochs[k].t) << path << " row " << k;
    }
    return traj.points.size();
  }

  nlohmann::json Sidecar() const {
    std::ifstream f(P("out.csv") + ".json");
    return nlohmann::json::parse(f);
  }

  fs::path dir_;
  Rig rig_;
  OfsLog ofs_;
  std::vector<CameraFix> camera_;
  OnlineConfig config_;
};

// Synchronous (the file replay default): the failing solve stops input at its epoch; that
// epoch and every one before it are written, with the final estimates produced before the
// failure and the sidecar; exit code 1 with the reason on stderr.
TEST_F(OnlineSession, SolverFailureWritesEveryEpochAndExitsOne) {
  size_t given = 0, final = 0;
  Expected(&given, &final);
  ASSERT_LT(given, ofs_.epochs.size());
  ASSERT_GT(final, 0u);
  std::string err;
  EXPECT_EQ(Run(&err), 1);
  EXPECT_NE(err.find("online: solver failed: injected fault in solve 12\n"), std::string::npos)
      << err;
  EXPECT_EQ(CheckPrefix(P("out.csv")), given);
  EXPECT_EQ(CheckPrefix(P("final.csv")), final);
  const nlohmann::json s = Sidecar();
  EXPECT_EQ(s["summary"]["error"], "solver failed: injected fault in solve 12") << s.dump();
  EXPECT_EQ(s["summary"]["epochs"], static_cast<int>(given));
}

// On the worker thread (--async): the failure reaches the session some epochs later (or at
// the end); every epoch published until then is written, the final estimates are those the
// worker produced before the failure (the same as synchronously), exit code 1.
TEST_F(OnlineSession, WorkerFailureWritesEveryEpochAndExitsOne) {
  size_t given = 0, final = 0;
  Expected(&given, &final);
  config_.async = true;
  std::string err;
  EXPECT_EQ(Run(&err), 1);
  EXPECT_NE(err.find("online: solver failed: injected fault in solve 12\n"), std::string::npos)
      << err;
  const size_t written = CheckPrefix(P("out.csv"));
  EXPECT_GE(written, given);
  EXPECT_EQ(CheckPrefix(P("final.csv")), final);
  const nlohmann::json s = Sidecar();
  EXPECT_EQ(s["summary"]["error"], "solver failed: injected fault in solve 12") << s.dump();
  EXPECT_EQ(s["summary"]["asynchronous"], true);
}

// Without a failure the hook changes nothing: exit 0, every epoch written.
TEST_F(OnlineSession, WithoutAFailureEveryEpochIsWritten) {
  config_.before_solve = [](int) {};
  std::string err;
  EXPECT_EQ(Run(&err), 0) << err;
  EXPECT_EQ(CheckPrefix(P("out.csv")), ofs_.epochs.size());
  EXPECT_EQ(CheckPrefix(P("final.csv")), ofs_.epochs.size());
  EXPECT_TRUE(Sidecar()["summary"]["error"].is_null());
}

}  // namespace
}  // namespace ofsfuse::pipeline
