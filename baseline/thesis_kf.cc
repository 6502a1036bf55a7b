#include "baseline/thesis_kf.h"

#include <Eigen/Dense>
#include <map>
#include <string>

#include "core/error.h"
#include "core/reading_use.h"

namespace ofsfuse::baseline {
namespace {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat36 = Eigen::Matrix<double, 3, 6>;

// A_r^+ for each subset r of reporting sensors (bit i set: sensor i reported), computed once.
class IncrementSolver {
 public:
  explicit IncrementSolver(const Rig& rig)
      : rig_(rig), A_(ThesisA(rig)), n_(int(rig.sensors.size())) {}

  // dt: the epoch's interval. Readings the sensor cannot produce (core/reading_use.h: beyond
  // max_count or the speed limit, or across a time gap) are left out like an empty field and
  // counted in *implausible; the thesis' method is otherwise unchanged.
  Eigen::Vector3d Solve(const OfsEpoch& epoch, double dt, int* implausible) {
    unsigned long mask = 0;
    int m = 0;
    for (int i = 0; i < n_; ++i) {
      const OfsReading& r = epoch.readings[i];
      if (r.valid && !IsPlausible(r, rig_.sensors[i], rig_.limits, dt)) {
        ++*implausible;
        continue;
      }
      if (r.valid) {
        mask |= 1ul << i;
        ++m;
      }
    }
    if (m == 0) return Eigen::Vector3d::Zero();
    auto it = pinv_.find(mask);
    if (it == pinv_.end()) {
      Eigen::MatrixXd A_r(2 * m, 3);
      for (int i = 0, r = 0; i < n_; ++i) {
        if (!(mask & (1ul << i))) continue;
        A_r.middleRows(2 * r, 2) = A_.middleRows(2 * i, 2);
        ++r;
      }
      // Minimum-norm least squares, also when a single sensor leaves A_r rank 2.
      it = pinv_.emplace(mask, A_r.completeOrthogonalDecomposition().pseudoInverse()).first;
    }
    Eigen::VectorXd dz(2 * m);
    for (int i = 0, r = 0; i < n_; ++i) {
      if (!(mask & (1ul << i))) continue;
      dz(2 * r) = epoch.readings[i].dx;
      dz(2 * r + 1) = epoch.readings[i].dy;
      ++r;
    }
    return it->second * dz;
  }

 private:
  const Rig& rig_;
  Eigen::MatrixXd A_;
  int n_;
  std::map<unsigned long, Eigen::MatrixXd> pinv_;
};

// The OFS pose track in G (eqs. 5.16-5.17), anchored at the last fix.
class OfsTrack {
 public:
  explicit OfsTrack(OfsIntegration integration) : integration_(integration) {}

  void Anchor(const SE2d& T_GB) {
    anchor_ = pose_ = T_GB;
    sum_B_.setZero();
  }

  // Adds the fraction f of a body increment DeltaS.
  void Add(const Eigen::Vector3d& dS, double f) {
    if (f <= 0.0) return;
    if (integration_ == OfsIntegration::kIncremental) {
      pose_ = SE2d(pose_.translation() + pose_.rotation() * (f * dS.head<2>()),
                   pose_.yaw() + f * dS.z());
    } else {
      sum_B_ += f * dS;
      pose_ = SE2d(anchor_.translation() + anchor_.rotation() * sum_B_.head<2>(),
                   anchor_.yaw() + sum_B_.z());
    }
  }

  const SE2d& pose() const { return pose_; }

 private:
  OfsIntegration integration_;
  SE2d anchor_, pose_;
  Eigen::Vector3d sum_B_ = Eigen::Vector3d::Zero();
};

// Constant-velocity KF of eqs. 5.18-5.19.
class CvKalman {
 public:
  explicit CvKalman(const ThesisKfTuning& tuning) : tuning_(tuning) {}

  void Init(double t, const SE2d& T_GB, const Cov3& cov) {
    t_ = t;
    x_.setZero();
    P_.setZero();
    P_.bottomRightCorner<3, 3>().diagonal() << Sq(tuning_.init_vel_sigma_mps),
        Sq(tuning_.init_vel_sigma_mps), Sq(tuning_.init_yaw_rate_sigma_radps);
    ResetPose(T_GB, cov);
  }

  // Re-initialisation at a fix (eqs. 5.20-5.21): pose and its covariance from the camera,
  // velocity and its covariance kept, cross terms dropped.
  void ResetPose(const SE2d& T_GB, const Cov3& cov) {
    x_.head<3>() << T_GB.x(), T_GB.y(), T_GB.yaw();
    P_.topLeftCorner<3, 3>() = 0.5 * (cov + cov.transpose());
    P_.topRightCorner<3, 3>().setZero();
    P_.bottomLeftCorner<3, 3>().setZero();
  }

  void Predict(double t) {
    const double dt = t - t_;
    if (dt <= 0.0) return;
    Mat6 F = Mat6::Identity();
    F.topRightCorner<3, 3>() = dt * Eigen::Matrix3d::Identity();
    const double q[3] = {tuning_.q_pos_m2_per_s3, tuning_.q_pos_m2_per_s3,
                         tuning_.q_yaw_rad2_per_s3};
    Mat6 Q = Mat6::Zero();
    for (int i = 0; i < 3; ++i) {
      Q(i, i) = q[i] * dt * dt * dt / 3.0;
      Q(i, i + 3) = Q(i + 3, i) = q[i] * dt * dt / 2.0;
      Q(i + 3, i + 3) = q[i] * dt;
    }
    x_ = F * x_;
    x_(2) = WrapAngle(x_(2));
    P_ = F * P_ * F.transpose() + Q;
    t_ = t;
  }

  void Update(const SE2d& z, const Cov3& R) {
    Mat36 H = Mat36::Zero();
    H.leftCols<3>().setIdentity();
    Eigen::Vector3d innov(z.x() - x_(0), z.y() - x_(1), WrapAngle(z.yaw() - x_(2)));
    const Eigen::Matrix3d S = H * P_ * H.transpose() + R;
    const Eigen::Matrix<double, 6, 3> K = P_ * H.transpose() * S.inverse();
    x_ += K * innov;
    x_(2) = WrapAngle(x_(2));
    const Mat6 IKH = Mat6::Identity() - K * H;
    P_ = IKH * P_ * IKH.transpose() + K * R * K.transpose();  // Joseph form
  }

  SE2d pose() const { return SE2d(x_(0), x_(1), x_(2)); }
  Cov3 pose_cov() const { return P_.topLeftCorner<3, 3>(); }
  Eigen::Vector3d vel_B() const {
    const Eigen::Vector2d v_B = Rotation2(-x_(2)) * x_.segment<2>(3);
    return Eigen::Vector3d(v_B.x() + 0.0, v_B.y() + 0.0, x_(5) + 0.0);  // no -0 in files
  }

 private:
  static double Sq(double v) { return v * v; }
  ThesisKfTuning tuning_;
  double t_ = 0.0;
  Vec6 x_ = Vec6::Zero();
  Mat6 P_ = Mat6::Zero();
};

}  // namespace

OfsIntegration ParseOfsIntegration(const std::string& s) {
  if (s == "incremental") return OfsIntegration::kIncremental;
  if (s == "cumulative") return OfsIntegration::kCumulative;
  throw InputError("--integration: expected incremental or cumulative, got '" + s + "'");
}

std::string ToString(OfsIntegration integration) {
  return integration == OfsIntegration::kIncremental ? "incremental" : "cumulative";
}

Eigen::Vector3d ThesisBodyIncrement(const Rig& rig, const OfsEpoch& epoch) {
  if (epoch.readings.size() != rig.sensors.size())
    throw InputError("OFS epoch has " + std::to_string(epoch.readings.size()) +
                     " readings, the rig has " + std::to_string(rig.sensors.size()) + " sensors");
  IncrementSolver solver(rig);
  int implausible = 0;
  return solver.Solve(epoch, 0.0, &implausible);
}

ThesisKfResult RunThesisKfDetailed(const Rig& rig, const OfsLog& ofs,
                                   const std::vector<CameraFix>& fixes,
                                   const ThesisKfOptions& options) {
  const int n_sensors = static_cast<int>(rig.sensors.size());
  if (n_sensors == 0) throw InputError("thesis KF: the rig has no sensors");
  if (n_sensors > 31) throw InputError("thesis KF: more than 31 sensors");
  for (const OfsEpoch& e : ofs.epochs) {
    if (static_cast<int>(e.readings.size()) != n_sensors)
      throw InputError("thesis KF: an OFS epoch has " + std::to_string(e.readings.size()) +
                       " readings, the rig has " + std::to_string(n_sensors) + " sensors");
  }
  for (size_t i = 1; i < fixes.size(); ++i) {
    if (fixes[i].t < fixes[i - 1].t)
      throw InputError("thesis KF: camera fixes are not in time order (fix " + std::to_string(i) +
                       ")");
  }
  ThesisKfResult result;
  result.trajectory.has_cov = true;
  result.trajectory.has_vel = true;
  if (ofs.epochs.empty()) throw InputError("thesis KF: the OFS log is empty");

  // Rig-derived measurement noise of the OFS pose in B (ThesisKfTuning).
  const Eigen::MatrixXd A_pinv = ThesisAPseudoInverse(rig);
  const Eigen::Matrix3d R_B = rig.count_sigma * rig.count_sigma * options.tuning.r_scale *
                              options.tuning.r_scale * A_pinv * A_pinv.transpose();
  auto measurement_cov = [&](double yaw) {
    Eigen::Matrix3d Rot = Eigen::Matrix3d::Identity();
    Rot.topLeftCorner<2, 2>() = Rotation2(yaw);
    Eigen::Matrix3d R = Rot * R_B * Rot.transpose();
    R(0, 0) += options.tuning.r_floor_xy_m * options.tuning.r_floor_xy_m;
    R(1, 1) += options.tuning.r_floor_xy_m * options.tuning.r_floor_xy_m;
    R(2, 2) += options.tuning.r_floor_yaw_rad * options.tuning.r_floor_yaw_rad;
    return R;
  };

  IncrementSolver solver(rig);
  OfsTrack track(options.integration);
  CvKalman kf(options.tuning);
  bool anchored = false;
  size_t f = 0;
  const double t0 = ofs.epochs.front().t;
  while (f < fixes.size() && fixes[f].t < t0) {
    ++result.fixes_ignored;
    ++f;
  }

  auto apply_fix = [&](const CameraFix& fix) {
    const Cov3 cov = CameraFixCovariance(rig, fix);
    if (anchored) {
      BiasReset reset;
      reset.t = fix.t;
      reset.T_GB_ofs = track.pose();
      reset.T_GB_cam = fix.T_GB;
      reset.bias << track.pose().x() - fix.T_GB.x(), track.pose().y() - fix.T_GB.y(),
          WrapAngle(track.pose().yaw() - fix.T_GB.yaw());
      result.resets.push_back(reset);
      kf.Predict(fix.t);
      kf.ResetPose(fix.T_GB, cov);
    } else {
      kf.Init(fix.t, fix.T_GB, cov);
      anchored = true;
    }
    track.Anchor(fix.T_GB);
  };

  for (size_t k = 0; k < ofs.epochs.size(); ++k) {
    const OfsEpoch& epoch = ofs.epochs[k];
    const double t_k = epoch.t;
    Eigen::Vector3d dS = Eigen::Vector3d::Zero();
    double t_prev = t_k, dt = 0.0;
    if (k > 0) {
      t_prev = ofs.epochs[k - 1].t;
      dt = t_k - t_prev;
      dS = solver.Solve(epoch, dt, &result.readings_implausible);
    }
    double used = 0.0;  // fraction of this epoch's increment already integrated
    bool fix_at_epoch = false;
    while (f < fixes.size() && fixes[f].t <= t_k) {
      const CameraFix& fix = fixes[f++];
      const double s = dt > 0.0 ? (fix.t - t_prev) / dt : 1.0;
      if (anchored) track.Add(dS, s - used);
      apply_fix(fix);
      used = s;
      fix_at_epoch = (fix.t == t_k);
    }
    if (!anchored) continue;
    track.Add(dS, 1.0 - used);
    kf.Predict(t_k);
    if (!fix_at_epoch) kf.Update(track.pose(), measurement_cov(track.pose().yaw()));

    TrajectoryPoint p;
    p.t = t_k;
    p.T_GB = kf.pose();
    p.cov = kf.pose_cov();
    p.vel_B = kf.vel_B();
    result.trajectory.points.push_back(p);
    TrajectoryPoint o;
    o.t = t_k;
    o.T_GB = track.pose();
    result.ofs_track.points.push_back(o);
  }
  result.fixes_ignored += static_cast<int>(fixes.size() - f);
  if (result.trajectory.points.empty())
    throw InputError(
        "thesis KF: no camera fix within the OFS log's time span (the thesis needs "
        "a fix to anchor the OFS track in G)");
  return result;
}

Trajectory RunThesisKf(const Rig& rig, const OfsLog& ofs, const std::vector<CameraFix>& fixes,
                       const ThesisKfOptions& options) {
  return RunThesisKfDetailed(rig, ofs, fixes, options).trajectory;
}

}  // namespace ofsfuse::baseline
