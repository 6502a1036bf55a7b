#include "calib/slide_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <sstream>

#include <ceres/ceres.h>

#include "calib/identifiability.h"
#include "calib/rig_factors.h"
#include "core/error.h"
#include <fmt/printf.h>

namespace ofsfuse::calib {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double Atan2(const Eigen::Vector2d& v) { return std::atan2(v.y(), v.x()); }

// Weighted circular mean of angles and its spread 1 - |mean resultant| (0: all equal).
struct CircularMean {
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  double weight = 0.0;
  void Add(double a, double w) {
    sum += w * Eigen::Vector2d(std::cos(a), std::sin(a));
    weight += w;
  }
  double Mean() const { return Atan2(sum); }
  double Spread() const { return weight > 0.0 ? 1.0 - sum.norm() / weight : 1.0; }
};

struct ClosedForm {
  Eigen::Vector4d block;
  double spread = 1.0;  // circular spread of the per-step mount angles
  bool have_translation = false, have_rotation = false;
};

// Eqs. 5.6-5.8 for one sensor with handedness h, in DESIGN.md's parameterisation.
//  translation d:  c = (1/k) H R(-beta) d  =>  k = |d| / |c|, beta = atan2(d) - atan2(H c)
//  rotation theta about B's origin:  c = (theta/k) H R(-beta) J p  =>  r = k |c| / |theta|,
//    bearing of p = atan2(R(beta) H c sign(theta)) - pi/2, tau = bearing - beta.
// k and r are ratios of sums (eq. 5.7 sums over the steps; the same for 5.6 weights each step by
// its length), angles are circular means weighted by |d| and |theta|.
ClosedForm SolveClosedForm(const std::vector<StepCounts>& steps, int sensor, int h,
                           const OfsSensor& guess, const SlideCalibrationOptions& o) {
  ClosedForm cf;
  double sum_d = 0.0, sum_c = 0.0;
  CircularMean beta_mean;
  for (const StepCounts& s : steps) {
    if (!s.valid[sensor]) continue;
    const Eigen::Vector2d d = s.delta.translation();
    if (std::abs(s.delta.yaw()) >= o.rotation_tol_rad || d.norm() < o.translation_tol_m) continue;
    Eigen::Vector2d c = s.counts[sensor];
    if (c.norm() == 0.0) continue;
    c.y() *= h;
    sum_d += d.norm();
    sum_c += c.norm();
    beta_mean.Add(Atan2(d) - Atan2(c), d.norm());
  }
  double k = guess.scale_m_per_count, beta = guess.mount_angle_rad;
  if (sum_c > 0.0) {
    cf.have_translation = true;
    k = sum_d / sum_c;
    beta = beta_mean.Mean();
    cf.spread = beta_mean.Spread();
  }
  double sum_abs_c = 0.0, sum_theta = 0.0;
  CircularMean tau_mean;
  for (const StepCounts& s : steps) {
    if (!s.valid[sensor]) continue;
    const double theta = s.delta.yaw();
    if (std::abs(theta) < o.rotation_tol_rad ||
        s.delta.translation().norm() >= o.translation_tol_m) {
      continue;
    }
    Eigen::Vector2d c = s.counts[sensor];
    if (c.norm() == 0.0) continue;
    c.y() *= h;
    const Eigen::Vector2d u = Rotation2(beta) * c * (theta > 0.0 ? 1.0 : -1.0);
    sum_abs_c += c.norm();
    sum_theta += std::abs(theta);
    tau_mean.Add(Atan2(u) - kPi / 2.0 - beta, std::abs(theta));
  }
  Eigen::Vector2d p = guess.p_B;
  if (sum_theta > 0.0) {
    cf.have_rotation = true;
    const double r = k * sum_abs_c / sum_theta;
    const double tau = tau_mean.Mean();
    p = r * Eigen::Vector2d(std::cos(tau + beta), std::sin(tau + beta));
  }
  cf.block << p.x(), p.y(), WrapAngle(beta), k;
  return cf;
}

struct Refined {
  Eigen::Vector4d block;
  Eigen::Matrix4d cov = Eigen::Matrix4d::Zero();
  std::vector<bool> held = std::vector<bool>(4, false);
  double cost = 0.0, residual_var = 0.0;
  int residuals = 0;
  bool cov_ok = false;
  std::vector<std::string> warnings;
};

// Eqs. 5.9-5.11 for one sensor with handedness h, from start.
Refined Refine(const std::vector<StepCounts>& steps, int sensor, int h, const Eigen::Vector4d& start,
               const OfsSensor& guess, double count_sigma, const SlideCalibrationOptions& o) {
  Refined out;
  out.block = start;
  ceres::Problem problem;
  for (const StepCounts& s : steps) {
    if (!s.valid[sensor]) continue;
    problem.AddResidualBlock(SlideCountFactor::Create(s.xi, s.counts[sensor], h, 1.0), nullptr,
                             out.block.data());
    out.residuals += 2;
  }
  if (out.residuals == 0) return out;

  // Identifiability at the start: information J^T J / sigma^2, sigma = count_sigma per axis
  // per step (the chip keeps its remainder, so a step's summed error is bounded by a count).
  ceres::CRSMatrix jac;
  problem.Evaluate(ceres::Problem::EvaluateOptions(), nullptr, nullptr, nullptr, &jac);
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(jac.num_rows, jac.num_cols);
  for (int r = 0; r < jac.num_rows; ++r) {
    for (int i = jac.rows[r]; i < jac.rows[r + 1]; ++i) J(r, jac.cols[i]) = jac.values[i];
  }
  const Eigen::MatrixXd info = J.transpose() * J / (count_sigma * count_sigma);
  const std::vector<std::string> names = {guess.name + ".px", guess.name + ".py",
                                          guess.name + ".mount_angle", guess.name + ".scale"};
  const Identifiability id = CheckIdentifiability(info, names, NaturalUnits(guess), o.max_sd);
  out.warnings = id.warnings;
  std::vector<int> held;
  const Eigen::Vector4d g = ToRigBlock(guess);
  for (int j : id.weak_params) {
    out.held[j] = true;
    out.block(j) = g(j);
    held.push_back(j);
  }
  if (static_cast<int>(held.size()) == kRigBlockSize) {
    problem.SetParameterBlockConstant(out.block.data());
  } else if (!held.empty()) {
    problem.SetManifold(out.block.data(), new ceres::SubsetManifold(kRigBlockSize, held));
  }

  ceres::Solver::Options options;
  options.linear_solver_type = ceres::DENSE_QR;
  options.max_num_iterations = 100;
  options.function_tolerance = 1e-14;
  options.gradient_tolerance = 1e-16;
  options.parameter_tolerance = 1e-14;
  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  out.cost = summary.final_cost;
  const int n_free = kRigBlockSize - static_cast<int>(held.size());
  const int dof = out.residuals - n_free;
  out.residual_var = dof > 0 ? 2.0 * out.cost / dof : kNaN;

  if (n_free > 0 && dof > 0) {
    ceres::Covariance::Options cov_options;
    cov_options.algorithm_type = ceres::DENSE_SVD;
    ceres::Covariance covariance(cov_options);
    std::vector<std::pair<const double*, const double*>> blocks = {
        {out.block.data(), out.block.data()}};
    if (covariance.Compute(blocks, &problem)) {
      Eigen::Matrix<double, 4, 4, Eigen::RowMajor> c;
      covariance.GetCovarianceBlock(out.block.data(), out.block.data(), c.data());
      // Unit-weight residuals: the Ceres covariance times the residual variance s^2.
      out.cov = c * out.residual_var;
      out.cov_ok = true;
    }
  }
  return out;
}

}  // namespace

std::vector<StepCounts> SumStepCounts(const OfsLog& log, const std::vector<SlideStep>& steps,
                                      int num_sensors) {
  std::vector<StepCounts> out;
  const auto& e = log.epochs;
  for (const SlideStep& step : steps) {
    StepCounts s;
    s.delta = step.delta;
    s.xi = step.delta.Log();
    s.counts.assign(num_sensors, Eigen::Vector2d::Zero());
    s.valid.assign(num_sensors, false);
    // The log must cover the step: a reading's interval is (t_k-1, t_k].
    if (e.size() < 2 || step.t_start < e.front().t || step.t_end > e.back().t) {
      out.push_back(s);
      continue;
    }
    s.valid.assign(num_sensors, true);
    // First epoch k >= 1 with t_k > t_start; then while t_k-1 < t_end.
    auto it = std::upper_bound(e.begin() + 1, e.end(), step.t_start,
                               [](double t, const OfsEpoch& ep) { return t < ep.t; });
    for (; it != e.end() && (it - 1)->t < step.t_end; ++it) {
      ++s.readings;
      for (int i = 0; i < num_sensors; ++i) {
        const OfsReading& r = it->readings[i];
        if (!r.valid) {
          s.valid[i] = false;
          continue;
        }
        s.counts[i] += Eigen::Vector2d(r.dx, r.dy);
      }
    }
    if (s.readings == 0) s.valid.assign(num_sensors, false);
    out.push_back(s);
  }
  return out;
}

SlideCalibrationResult CalibrateSlides(const Rig& guess, const OfsLog& log,
                                       const std::vector<SlideStep>& steps,
                                       const SlideCalibrationOptions& options) {
  const int n = static_cast<int>(guess.sensors.size());
  if (log.num_sensors != n) {
    throw InputError("calibrate-ofs: the OFS log has " + std::to_string(log.num_sensors) +
                     " sensors, the rig guess " + std::to_string(n));
  }
  const std::vector<StepCounts> counts = SumStepCounts(log, steps, n);
  SlideCalibrationResult result;
  result.closed_form = guess;
  result.refined = guess;
  int covered = 0;
  for (size_t j = 0; j < counts.size(); ++j) {
    if (counts[j].readings > 0) {
      ++covered;
    } else {
      result.warnings.push_back(fmt::sprintf(
          "step %zu (%g..%g s) is not covered by the OFS log: not used", j + 1, steps[j].t_start,
          steps[j].t_end));
    }
  }
  if (covered == 0) throw InputError("calibrate-ofs: no slide step lies within the OFS log");
  const double sigma = guess.count_sigma > 0.0 ? guess.count_sigma : 0.5;

  for (int i = 0; i < n; ++i) {
    const OfsSensor& g = guess.sensors[i];
    SensorFit fit;
    for (const StepCounts& s : counts) fit.steps_used += (s.readings > 0 && s.valid[i]) ? 1 : 0;
    const int skipped = covered - fit.steps_used;
    if (skipped > 0) {
      result.warnings.push_back(fmt::sprintf(
          "%s: %d step(s) with an empty reading are not used for this sensor", g.name.c_str(),
          skipped));
    }
    // Closed form: both handedness, the one whose per-step mount angles agree better.
    const ClosedForm cf_r = SolveClosedForm(counts, i, +1, g, options);
    const ClosedForm cf_l = SolveClosedForm(counts, i, -1, g, options);
    const int h_cf = cf_r.spread <= cf_l.spread ? +1 : -1;
    OfsSensor& s_cf = result.closed_form.sensors[i];
    FromRigBlock((h_cf > 0 ? cf_r : cf_l).block.data(), &s_cf);
    s_cf.handedness = h_cf;
    if (!cf_r.have_translation) {
      result.warnings.push_back(g.name +
                                ": no pure translation step: the closed form keeps the guess's "
                                "scale and mount angle");
    }
    if (!cf_r.have_rotation) {
      result.warnings.push_back(
          g.name + ": no pure rotation step: the closed form keeps the guess's position");
    }

    // Refinement, both handedness; the better fit is kept.
    const Refined ref_r = Refine(counts, i, +1, cf_r.block, g, sigma, options);
    const Refined ref_l = Refine(counts, i, -1, cf_l.block, g, sigma, options);
    int h = ref_r.cost <= ref_l.cost ? +1 : -1;
    const double lo = std::min(ref_r.cost, ref_l.cost), hi = std::max(ref_r.cost, ref_l.cost);
    if (!(hi >= options.handedness_cost_ratio * lo)) {
      result.warnings.push_back(fmt::sprintf(
          "%s: handedness not decided by the fit (costs right %.4g, left %.4g): the guess's "
          "%s is kept",
          g.name.c_str(), ref_r.cost, ref_l.cost, g.handedness > 0 ? "right" : "left"));
      h = g.handedness;
    } else if (h != g.handedness) {
      result.warnings.push_back(fmt::sprintf(
          "%s: handedness corrected to %s (refined cost %.4g against %.4g as in the guess)",
          g.name.c_str(), h > 0 ? "right" : "left", lo, hi));
    }
    const Refined& ref = h > 0 ? ref_r : ref_l;
    for (const std::string& w : ref.warnings) result.warnings.push_back(w);
    fit.sensor = g;
    FromRigBlock(ref.block.data(), &fit.sensor);
    fit.sensor.handedness = h;
    fit.cost = ref.cost;
    fit.cost_other = h > 0 ? ref_l.cost : ref_r.cost;
    fit.residual_var = ref.residual_var;
    fit.rms_counts = ref.residuals > 0 ? std::sqrt(2.0 * ref.cost / ref.residuals) : kNaN;
    fit.cov = ref.cov;
    for (int j = 0; j < kRigBlockSize; ++j) {
      fit.sd(j) = (ref.cov_ok && !ref.held[j]) ? std::sqrt(std::max(0.0, ref.cov(j, j))) : kNaN;
    }
    const Eigen::Vector2d p = fit.sensor.p_B;
    if (ref.cov_ok && !ref.held[0] && !ref.held[1] && p.norm() > 0.0) {
      const Eigen::Vector2d u = p.normalized();
      fit.sd_r_m = std::sqrt(std::max(0.0, u.dot(ref.cov.topLeftCorner<2, 2>() * u)));
    } else {
      fit.sd_r_m = kNaN;
    }
    result.refined.sensors[i] = fit.sensor;
    result.fits.push_back(fit);
  }
  return result;
}

std::string FormatRigTable(const Rig& rig, const std::vector<SensorFit>& fits,
                           const std::string& title) {
  auto pm = [](double v, double sd, int prec) {
    if (std::isnan(sd)) return fmt::sprintf("%.*f", prec, v);
    return fmt::sprintf("%.*f +- %.*f", prec, v, prec, sd);
  };
  std::string out = title + "\n";
  out += fmt::sprintf("%-8s %-22s %-20s %-20s %-20s %-20s %s\n", "sensor", "k [mm/ct.]",
                     "r [mm]", "mount [deg]", "px [mm]", "py [mm]", "hand");
  for (size_t i = 0; i < rig.sensors.size(); ++i) {
    const OfsSensor& s = rig.sensors[i];
    const bool have = i < fits.size();
    const double nan = kNaN;
    const double sd_k = have ? fits[i].sd(3) : nan, sd_b = have ? fits[i].sd(2) : nan;
    const double sd_x = have ? fits[i].sd(0) : nan, sd_y = have ? fits[i].sd(1) : nan;
    const double sd_r = have ? fits[i].sd_r_m : nan;
    out += fmt::sprintf("%-8s %-22s %-20s %-20s %-20s %-20s %s\n", s.name.c_str(),
                  pm(s.scale_m_per_count * 1e3, sd_k * 1e3, 5).c_str(),
                  pm(s.p_B.norm() * 1e3, sd_r * 1e3, 2).c_str(),
                  pm(s.mount_angle_rad * 180.0 / kPi, sd_b * 180.0 / kPi, 3).c_str(),
                  pm(s.p_B.x() * 1e3, sd_x * 1e3, 2).c_str(),
                  pm(s.p_B.y() * 1e3, sd_y * 1e3, 2).c_str(), s.handedness > 0 ? "right" : "left");
  }
  return out;
}

}  // namespace ofsfuse::calib
