#include "calib/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>

#include <ceres/ceres.h>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include <fmt/printf.h>
#include "calib/rig_factors.h"
#include "core/error.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/motion_smoothness_factor.h"
#include "factors/pose_prior_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"
#include "graph/batch_smoother.h"

namespace ofsfuse::calib {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The state and the factors' bookkeeping of one self-calibration problem.
struct State {
  std::vector<Eigen::Vector3d> poses;  // [x, y, yaw] per epoch
  std::vector<Eigen::Vector4d> rig;    // [px, py, beta, k] per sensor
  std::vector<int> handedness;
};

struct SolveOutput {
  double cost = 0.0;
  bool usable = false;
  int fixes_used = 0;
  double chi2 = 0.0;
  int dof = 0;
  Eigen::MatrixXd info_data;  // rig block of the data information, poses marginalised
  Eigen::MatrixXd info_post;  // the same with the rig priors
};

class Problem {
 public:
  Problem(const Rig& guess, const OfsLog& log, const std::vector<CameraFix>& fixes,
          const SelfCalibrationOptions& o)
      : guess_(guess), log_(log), fixes_(fixes), o_(o) {}

  // Solves from *state (updated). held[i][j]: parameter j of sensor i kept constant.
  SolveOutput Solve(State* state, const std::vector<std::vector<int>>& held, bool information,
                    std::vector<std::string>* warnings, int max_iterations = -1) const {
    const int n_epochs = static_cast<int>(log_.epochs.size());
    const int n_sensors = static_cast<int>(guess_.sensors.size());
    ceres::Problem::Options problem_options;
    problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    ceres::Problem problem(problem_options);
    factors::Se2Manifold se2;
    ceres::HuberLoss ofs_loss(o_.ofs_loss_scale), camera_loss(o_.camera_loss_scale);
    for (Eigen::Vector3d& p : state->poses) {
      problem.AddParameterBlock(p.data(), 3, &se2);
    }
    std::vector<std::unique_ptr<ceres::SubsetManifold>> subsets;
    for (int i = 0; i < n_sensors; ++i) {
      problem.AddParameterBlock(state->rig[i].data(), kRigBlockSize);
      if (static_cast<int>(held[i].size()) == kRigBlockSize) {
        problem.SetParameterBlockConstant(state->rig[i].data());
      } else if (!held[i].empty()) {
        subsets.push_back(std::make_unique<ceres::SubsetManifold>(kRigBlockSize, held[i]));
        problem.SetManifold(state->rig[i].data(), subsets.back().get());
      }
    }
    std::vector<ceres::ResidualBlockId> data_blocks;
    const double sigma = o_.count_sigma > 0.0 ? o_.count_sigma : guess_.count_sigma;
    const Eigen::Matrix2d S_counts = Eigen::Matrix2d::Identity() / sigma;
    for (int k = 1; k < n_epochs; ++k) {
      for (int i = 0; i < n_sensors; ++i) {
        const OfsReading& r = log_.epochs[k].readings[i];
        if (!r.valid || IsSaturated(r)) continue;
        data_blocks.push_back(problem.AddResidualBlock(
            RigOfsCountFactor::Create(Eigen::Vector2d(r.dx, r.dy), state->handedness[i],
                                      S_counts),
            &ofs_loss, state->poses[k - 1].data(), state->poses[k].data(),
            state->rig[i].data()));
      }
    }
    const double t_first = log_.epochs.front().t, t_last = log_.epochs.back().t;
    SolveOutput out;
    for (const CameraFix& f : fixes_) {
      if (!(f.t >= t_first && f.t <= t_last)) continue;
      auto it = std::upper_bound(log_.epochs.begin(), log_.epochs.end(), f.t,
                                 [](double t, const OfsEpoch& e) { return t < e.t; });
      int k = static_cast<int>(it - log_.epochs.begin()) - 1;
      k = std::clamp(k, 0, n_epochs - 2);
      const double s = std::clamp(
          (f.t - log_.epochs[k].t) / (log_.epochs[k + 1].t - log_.epochs[k].t), 0.0, 1.0);
      const Eigen::Vector3d z(f.T_GB.x(), f.T_GB.y(), f.T_GB.yaw());
      data_blocks.push_back(problem.AddResidualBlock(
          factors::InterpolatedCameraPoseFactor::Create(
              z, s, factors::SqrtInformation<3>(CameraFixCovariance(guess_, f))),
          &camera_loss, state->poses[k].data(), state->poses[k + 1].data()));
      ++out.fixes_used;
    }
    if (o_.motion_sigma_xy > 0.0 && o_.motion_sigma_yaw > 0.0) {
      for (int k = 0; k + 2 < n_epochs; ++k) {
        const double dta = log_.epochs[k + 1].t - log_.epochs[k].t;
        const double dtb = log_.epochs[k + 2].t - log_.epochs[k + 1].t;
        data_blocks.push_back(problem.AddResidualBlock(
            factors::MotionSmoothnessFactor::Create(dta, dtb, o_.motion_sigma_xy,
                                                    o_.motion_sigma_yaw),
            nullptr, state->poses[k].data(), state->poses[k + 1].data(),
            state->poses[k + 2].data()));
      }
    }
    data_blocks.push_back(problem.AddResidualBlock(
        factors::PosePriorFactor::Create(
            state->poses[0],
            factors::SqrtInformationFromSigmas<3>(Eigen::Vector3d(1.0, 1.0, kPi))),
        nullptr, state->poses[0].data()));
    std::vector<ceres::ResidualBlockId> prior_blocks;
    for (int i = 0; i < n_sensors; ++i) {
      const OfsSensor& g = guess_.sensors[i];
      const Eigen::Vector4d sd(o_.prior_sigma_position_m, o_.prior_sigma_position_m,
                               o_.prior_sigma_mount_rad,
                               o_.prior_sigma_scale_rel * g.scale_m_per_count);
      prior_blocks.push_back(problem.AddResidualBlock(
          RigPriorFactor::Create(ToRigBlock(g), sd), nullptr, state->rig[i].data()));
    }
    if (out.fixes_used == 0) throw InputError("calibrate-ofs: no camera fix lies within the log");

    ceres::Solver::Options options;
    options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
    options.max_num_iterations = max_iterations > 0 ? max_iterations : o_.max_iterations;
    options.num_threads = o_.num_threads;
    options.function_tolerance = 1e-10;
    ceres::Solver::Summary summary;
    ceres::Solve(options, &problem, &summary);
    out.cost = summary.final_cost;
    out.usable = summary.IsSolutionUsable();
    if (!out.usable && warnings) {
      warnings->push_back("self-calibration: Ceres returned no usable solution: " +
                          summary.message);
    }
    for (Eigen::Vector3d& p : state->poses) p(2) = WrapAngle(p(2));

    // Whitened residuals of the data (no loss) for chi2 / dof.
    {
      ceres::Problem::EvaluateOptions eo;
      eo.residual_blocks = data_blocks;
      eo.apply_loss_function = false;
      std::vector<double> res;
      problem.Evaluate(eo, nullptr, &res, nullptr, nullptr);
      for (double r : res) out.chi2 += r * r;
      int n_free = 3 * n_epochs;
      for (int i = 0; i < n_sensors; ++i) {
        n_free += kRigBlockSize - static_cast<int>(held[i].size());
      }
      out.dof = static_cast<int>(res.size()) - n_free;
    }
    if (information) ComputeInformation(&problem, state, data_blocks, prior_blocks, &out);
    return out;
  }

 private:
  // Rig block of the information: H = J^T J over (poses, rig), then H_rr - H_rp H_pp^-1 H_pr.
  void ComputeInformation(ceres::Problem* problem, State* state,
                          const std::vector<ceres::ResidualBlockId>& data_blocks,
                          const std::vector<ceres::ResidualBlockId>& prior_blocks,
                          SolveOutput* out) const {
    const int n_epochs = static_cast<int>(state->poses.size());
    const int n_sensors = static_cast<int>(state->rig.size());
    // Held parameters would be missing from the Jacobian: free them for the evaluation.
    for (int i = 0; i < n_sensors; ++i) {
      if (problem->IsParameterBlockConstant(state->rig[i].data())) {
        problem->SetParameterBlockVariable(state->rig[i].data());
      }
      if (problem->HasManifold(state->rig[i].data())) {
        problem->SetManifold(state->rig[i].data(), nullptr);
      }
    }
    ceres::Problem::EvaluateOptions eo;
    for (Eigen::Vector3d& p : state->poses) eo.parameter_blocks.push_back(p.data());
    for (Eigen::Vector4d& r : state->rig) eo.parameter_blocks.push_back(r.data());
    eo.residual_blocks = data_blocks;
    ceres::CRSMatrix crs;
    problem->Evaluate(eo, nullptr, nullptr, nullptr, &crs);
    std::vector<Eigen::Triplet<double>> trip;
    trip.reserve(crs.values.size());
    for (int r = 0; r < crs.num_rows; ++r) {
      for (int j = crs.rows[r]; j < crs.rows[r + 1]; ++j) {
        trip.emplace_back(r, crs.cols[j], crs.values[j]);
      }
    }
    Eigen::SparseMatrix<double> J(crs.num_rows, crs.num_cols);
    J.setFromTriplets(trip.begin(), trip.end());
    const int np = 3 * n_epochs, nr = kRigBlockSize * n_sensors;
    const Eigen::SparseMatrix<double> Jp = J.leftCols(np);
    const Eigen::MatrixXd Jr = Eigen::MatrixXd(J.rightCols(nr));
    const Eigen::SparseMatrix<double> Hpp = Eigen::SparseMatrix<double>(Jp.transpose() * Jp);
    const Eigen::MatrixXd Hpr = Jp.transpose() * Jr;
    const Eigen::MatrixXd Hrr = Jr.transpose() * Jr;
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Hpp);
    if (ldlt.info() != Eigen::Success) {
      out->info_data = Hrr;  // the poses are not determined either: no marginal
    } else {
      out->info_data = Hrr - Hpr.transpose() * ldlt.solve(Hpr);
    }
    Eigen::MatrixXd prior = Eigen::MatrixXd::Zero(nr, nr);
    for (int i = 0; i < n_sensors; ++i) {
      const OfsSensor& g = guess_.sensors[i];
      const Eigen::Vector4d sd(o_.prior_sigma_position_m, o_.prior_sigma_position_m,
                               o_.prior_sigma_mount_rad,
                               o_.prior_sigma_scale_rel * g.scale_m_per_count);
      prior.block<4, 4>(4 * i, 4 * i) = sd.cwiseInverse().cwiseAbs2().asDiagonal();
    }
    (void)prior_blocks;
    out->info_post = out->info_data + prior;
  }

  const Rig& guess_;
  const OfsLog& log_;
  const std::vector<CameraFix>& fixes_;
  const SelfCalibrationOptions& o_;
};

}  // namespace

SelfCalibrationResult SelfCalibrate(const Rig& guess, const OfsLog& log,
                                    const std::vector<CameraFix>& fixes,
                                    const SelfCalibrationOptions& options) {
  const int n_sensors = static_cast<int>(guess.sensors.size());
  if (log.num_sensors != n_sensors) {
    throw InputError("calibrate-ofs: the OFS log has " + std::to_string(log.num_sensors) +
                     " sensors, the rig guess " + std::to_string(n_sensors));
  }
  if (log.epochs.size() < 2) throw InputError("calibrate-ofs: the OFS log has fewer than 2 epochs");
  SelfCalibrationResult result;
  result.rig = guess;
  const Problem problem(guess, log, fixes, options);

  State start;
  for (const SE2d& T : graph::DeadReckoningGuess(guess, log, fixes, std::nullopt)) {
    start.poses.emplace_back(T.x(), T.y(), T.yaw());
  }
  for (const OfsSensor& s : guess.sensors) {
    start.rig.push_back(ToRigBlock(s));
    start.handedness.push_back(s.handedness);
  }
  const std::vector<std::vector<int>> none(n_sensors);
  State best = start;
  SolveOutput best_out = problem.Solve(&best, none, false, &result.warnings);
  result.cost_mirrored.assign(n_sensors, 0.0);
  if (options.test_handedness) {
    for (int i = 0; i < n_sensors; ++i) {
      // Mirrored sensor i from the guess's geometry, the other sensors as fitted so far.
      State trial = best;
      trial.handedness[i] = -best.handedness[i];
      trial.rig[i] = ToRigBlock(guess.sensors[i]);
      trial.poses = start.poses;
      // A few iterations tell a mirrored sensor apart (its cost stays orders of magnitude up).
      const SolveOutput out = problem.Solve(&trial, none, false, nullptr, 10);
      result.cost_mirrored[i] = out.cost;
      if (out.usable && out.cost * options.handedness_cost_ratio < best_out.cost) {
        result.warnings.push_back(fmt::sprintf(
            "%s: handedness corrected to %s (cost %.6g against %.6g)",
            guess.sensors[i].name.c_str(), trial.handedness[i] > 0 ? "right" : "left", out.cost,
            best_out.cost));
        result.cost_mirrored[i] = best_out.cost;
        best = trial;
        best_out = out;
      }
    }
  }
  // Identifiability at the solution; weak parameters go back to the guess and are held.
  best_out = problem.Solve(&best, none, true, nullptr);
  std::vector<std::string> names;
  Eigen::VectorXd units(kRigBlockSize * n_sensors);
  for (int i = 0; i < n_sensors; ++i) {
    const OfsSensor& g = guess.sensors[i];
    for (const char* p : {".px", ".py", ".mount_angle", ".scale"}) names.push_back(g.name + p);
    units.segment<4>(4 * i) = NaturalUnits(g);
  }
  result.identifiability =
      CheckIdentifiability(best_out.info_data, names, units, options.max_sd);
  std::vector<std::vector<int>> held(n_sensors);
  for (int j : result.identifiability.weak_params) {
    held[j / kRigBlockSize].push_back(j % kRigBlockSize);
    best.rig[j / kRigBlockSize](j % kRigBlockSize) = ToRigBlock(guess.sensors[j / 4])(j % 4);
  }
  for (const std::string& w : result.identifiability.warnings) result.warnings.push_back(w);
  if (!result.identifiability.weak_params.empty()) {
    best_out = problem.Solve(&best, held, true, &result.warnings);
  }

  result.final_cost = best_out.cost;
  result.chi2_per_dof = best_out.dof > 0 ? best_out.chi2 / best_out.dof : kNaN;
  Eigen::MatrixXd cov_post = best_out.info_post.inverse();
  for (int i = 0; i < n_sensors; ++i) {
    OfsSensor& s = result.rig.sensors[i];
    FromRigBlock(best.rig[i].data(), &s);
    s.handedness = best.handedness[i];
    Eigen::Matrix4d c = cov_post.block<4, 4>(4 * i, 4 * i);
    Eigen::Vector4d sd = c.diagonal().cwiseMax(0.0).cwiseSqrt();
    for (int j : held[i]) {
      sd(j) = kNaN;
      c.row(j).setZero();
      c.col(j).setZero();
    }
    result.cov.push_back(c);
    result.sd.push_back(sd);
  }
  result.usable = best_out.usable && std::isfinite(best_out.cost);
  for (const OfsSensor& s : result.rig.sensors) {
    result.usable = result.usable && s.p_B.allFinite() && std::isfinite(s.mount_angle_rad) &&
                    std::isfinite(s.scale_m_per_count) && s.scale_m_per_count > 0.0;
  }
  result.trajectory.points.reserve(log.epochs.size());
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    TrajectoryPoint p;
    p.t = log.epochs[k].t;
    p.T_GB = SE2d(best.poses[k](0), best.poses[k](1), best.poses[k](2));
    result.trajectory.points.push_back(p);
  }
  return result;
}

}  // namespace ofsfuse::calib
