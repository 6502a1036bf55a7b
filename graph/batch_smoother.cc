#include "graph/batch_smoother.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>

#include <ceres/ceres.h>
#include <Eigen/Dense>

#include "core/error.h"
#include "factors/bias_prior_factor.h"
#include "factors/bias_random_walk_factor.h"
#include "factors/camera_pose_factor.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/motion_smoothness_factor.h"
#include "factors/ofs_count_factor.h"
#include "factors/pose_prior_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"
#include "graph/marginal_covariance.h"

namespace ofsfuse::graph {


LossType ParseLossType(const std::string& s) {
  if (s == "none") return LossType::kNone;
  if (s == "huber") return LossType::kHuber;
  if (s == "cauchy") return LossType::kCauchy;
  throw InputError("unknown loss '" + s + "' (expected huber|cauchy|none)");
}

std::string ToString(LossType t) {
  switch (t) {
    case LossType::kNone: return "none";
    case LossType::kHuber: return "huber";
    case LossType::kCauchy: return "cauchy";
  }
  return "none";
}

SqualAction ParseSqualAction(const std::string& s) {
  if (s == "drop") return SqualAction::kDrop;
  if (s == "downweight") return SqualAction::kDownweight;
  throw InputError("unknown squal action '" + s + "' (expected drop|downweight)");
}

std::string ToString(SqualAction a) { return a == SqualAction::kDrop ? "drop" : "downweight"; }

namespace {

void CheckPositive(double v, const std::string& who, const char* name) {
  if (!(v > 0.0) || !std::isfinite(v)) {
    throw InputError(who + " option " + name + " must be positive, got " + std::to_string(v));
  }
}

}  // namespace

std::unique_ptr<ceres::LossFunction> MakeLoss(LossType type, double scale) {
  switch (type) {
    case LossType::kNone: return nullptr;
    case LossType::kHuber: return std::make_unique<ceres::HuberLoss>(scale);
    case LossType::kCauchy: return std::make_unique<ceres::CauchyLoss>(scale);
  }
  return nullptr;
}

void ValidateOptions(const BatchSmootherOptions& o, const std::string& who) {
  CheckPositive(o.bias_rw_sigma_additive, who, "bias_rw_sigma_additive");
  CheckPositive(o.bias_rw_sigma_scale, who, "bias_rw_sigma_scale");
  CheckPositive(o.bias_prior_sigma_additive, who, "bias_prior_sigma_additive");
  CheckPositive(o.bias_prior_sigma_scale, who, "bias_prior_sigma_scale");
  CheckPositive(o.squal_sigma_factor, who, "squal_sigma_factor");
  CheckPositive(o.ofs_loss_scale, who, "ofs_loss_scale");
  CheckPositive(o.camera_loss_scale, who, "camera_loss_scale");
  CheckPositive(o.prior_sigma_xy, who, "prior_sigma_xy");
  CheckPositive(o.prior_sigma_yaw, who, "prior_sigma_yaw");
  CheckPositive(o.initial_pose_sigma_xy, who, "initial_pose_sigma_xy");
  CheckPositive(o.initial_pose_sigma_yaw, who, "initial_pose_sigma_yaw");
  if (o.max_iterations < 0) throw InputError(who + " option max_iterations must be >= 0");
  if (o.num_threads < 1) throw InputError(who + " option num_threads must be >= 1");
  if ((o.motion_sigma_xy > 0.0) != (o.motion_sigma_yaw > 0.0)) {
    throw InputError(who + " options motion_sigma_xy and motion_sigma_yaw: both > 0 or both <= 0");
  }
}

namespace {

void ValidateInputs(const Rig& rig, const OfsLog& log) {
  if (rig.sensors.empty()) throw InputError("rig has no sensors");
  if (log.epochs.empty()) throw InputError("OFS log has no epochs");
  const size_t n = rig.sensors.size();
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    if (log.epochs[k].readings.size() != n) {
      throw InputError("OFS epoch " + std::to_string(k) + " has " +
                       std::to_string(log.epochs[k].readings.size()) + " sensors, the rig " +
                       std::to_string(n));
    }
    if (!std::isfinite(log.epochs[k].t))
      throw InputError("OFS epoch " + std::to_string(k) + ": t is not finite");
  }
}

// Index of the epoch interval [t_k, t_k+1] containing t (t_first <= t <= t_last).
int IntervalIndex(const std::vector<double>& t, double tc) {
  const auto it = std::upper_bound(t.begin(), t.end(), tc);
  int k = static_cast<int>(it - t.begin()) - 1;
  return std::clamp(k, 0, static_cast<int>(t.size()) - 2);
}

// Snap tolerance: a fix this close to an epoch is on it (clock resolution of the logs).
constexpr double kSnapTolS = 1e-9;

class ProgressCallback final : public ceres::IterationCallback {
 public:
  explicit ProgressCallback(std::ostream* os) : os_(os) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    (*os_) << "smooth: iter " << s.iteration << " cost " << s.cost << " |step| " << s.step_norm
           << " " << (s.step_is_successful ? "ok" : "rejected") << "\n";
    os_->flush();
    return ceres::SOLVER_CONTINUE;
  }

 private:
  std::ostream* os_;
};

struct TypeBlocks {
  std::string type;
  int dof = 0;
  double outlier_scale = -1.0;  // |r| above this is an outlier; < 0: never
  std::vector<ceres::ResidualBlockId> ids;
  // Blocks taken out of the problem (gated camera fixes): still evaluated for the statistics.
  std::vector<std::pair<ceres::CostFunction*, std::vector<double*>>> removed;
};

// The epochs of log whose t is after every earlier kept epoch's (duplicated rows and rows whose
// t goes backwards are left out). Returns the number left out; *first_bad its index in log.
int KeepIncreasing(const OfsLog& log, OfsLog* out, int* first_bad) {
  out->num_sensors = log.num_sensors;
  out->has_squal = log.has_squal;
  out->epochs.clear();
  out->epochs.reserve(log.epochs.size());
  int dropped = 0;
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    if (!out->epochs.empty() && !(log.epochs[k].t > out->epochs.back().t)) {
      if (dropped++ == 0) *first_bad = static_cast<int>(k);
      continue;
    }
    out->epochs.push_back(log.epochs[k]);
  }
  return dropped;
}

}  // namespace

std::vector<SE2d> DeadReckoningGuess(const Rig& rig, const OfsLog& log,
                                     const std::vector<CameraFix>& fixes,
                                     const std::optional<Eigen::Vector3d>& initial_pose_GB) {
  const int n_epochs = static_cast<int>(log.epochs.size());
  const int n_sensors = static_cast<int>(rig.sensors.size());
  std::vector<SE2d> dr(n_epochs);
  if (n_epochs == 0) return dr;
  const Eigen::MatrixXd A = ThesisA(rig);
  std::map<unsigned long long, Eigen::MatrixXd> pinv_by_mask;
  Eigen::Vector3d vel = Eigen::Vector3d::Zero();
  for (int k = 1; k < n_epochs; ++k) {
    const OfsEpoch& e = log.epochs[k];
    const double dt = e.t - log.epochs[k - 1].t;
    unsigned long long mask = 0;
    int n_valid = 0;
    for (int i = 0; i < n_sensors; ++i) {
      if (e.readings[i].valid) {
        mask |= 1ull << i;
        ++n_valid;
      }
    }
    Eigen::Vector3d xi = vel * dt;
    if (n_valid >= 2) {
      auto it = pinv_by_mask.find(mask);
      if (it == pinv_by_mask.end()) {
        Eigen::MatrixXd A_v(2 * n_valid, 3);
        for (int i = 0, r = 0; i < n_sensors; ++i) {
          if (mask & (1ull << i)) A_v.middleRows<2>(2 * r++) = A.middleRows<2>(2 * i);
        }
        it = pinv_by_mask.emplace(mask, A_v.completeOrthogonalDecomposition().pseudoInverse())
                 .first;
      }
      Eigen::VectorXd z(2 * n_valid);
      for (int i = 0, r = 0; i < n_sensors; ++i) {
        if (mask & (1ull << i)) z.segment<2>(2 * r++) << e.readings[i].dx, e.readings[i].dy;
      }
      xi = it->second * z;
      vel = xi / dt;
    }
    dr[k] = dr[k - 1] * SE2d::Exp(xi);
  }

  // Anchors: (time, pose). The dead-reckoned pose at an anchor time is interpolated along the
  // constant twist of its interval.
  std::vector<std::pair<double, SE2d>> anchors;
  const double t0 = log.epochs.front().t, t1 = log.epochs.back().t;
  if (initial_pose_GB) {
    anchors.emplace_back(t0, SE2d((*initial_pose_GB)(0), (*initial_pose_GB)(1),
                                  (*initial_pose_GB)(2)));
  }
  for (const CameraFix& f : fixes) {
    if (f.t >= t0 && f.t <= t1) anchors.emplace_back(f.t, f.T_GB);
  }
  std::stable_sort(anchors.begin(), anchors.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  if (anchors.empty()) return dr;

  std::vector<double> t(n_epochs);
  for (int k = 0; k < n_epochs; ++k) t[k] = log.epochs[k].t;
  // Global corrections C_a with C_a * T_dr(t_a) = T_anchor.
  std::vector<SE2d> corr;
  corr.reserve(anchors.size());
  for (const auto& [ta, T_a] : anchors) {
    SE2d T_dr_a = dr[0];
    if (n_epochs > 1) {
      const int k = IntervalIndex(t, ta);
      const double s = (ta - t[k]) / (t[k + 1] - t[k]);
      T_dr_a = Interpolate(dr[k], dr[k + 1], s);
    }
    corr.push_back(T_a * T_dr_a.Inverse());
  }
  std::vector<SE2d> out(n_epochs);
  size_t a = 0;
  for (int k = 0; k < n_epochs; ++k) {
    while (a + 1 < anchors.size() && anchors[a + 1].first <= t[k]) ++a;
    SE2d C = corr[a];
    if (t[k] > anchors[a].first && a + 1 < anchors.size()) {
      const double alpha = (t[k] - anchors[a].first) / (anchors[a + 1].first - anchors[a].first);
      C = Interpolate(corr[a], corr[a + 1], alpha);
    }
    out[k] = C * dr[k];
  }
  return out;
}

BatchSmoother::BatchSmoother(BatchSmootherOptions options) : options_(std::move(options)) {
  ValidateOptions(options_);
}

BatchSmootherResult BatchSmoother::Solve(const Rig& rig, const OfsLog& log,
                                         const std::vector<CameraFix>& fixes) const {
  ValidateInputs(rig, log);
  bool increasing = true;
  for (size_t k = 1; k < log.epochs.size() && increasing; ++k)
    increasing = log.epochs[k].t > log.epochs[k - 1].t;
  if (increasing) return SolveOrdered(rig, log, fixes);
  // Duplicated rows (a retransmission) and rows whose t goes backwards cannot be placed in the
  // graph: they are left out, counted and reported; the counts of a row left out are lost.
  OfsLog kept;
  int first_bad = 0;
  const int dropped = KeepIncreasing(log, &kept, &first_bad);
  BatchSmootherResult r = SolveOrdered(rig, kept, fixes);
  r.epochs_out_of_order = dropped;
  std::ostringstream w;
  w.precision(17);
  w << dropped << " OFS epochs whose t is not after the previous one (duplicated or backwards) "
    << "left out, the first at row " << first_bad << " (t=" << log.epochs[first_bad].t << ")";
  r.warnings.insert(r.warnings.begin(), w.str());
  return r;
}

BatchSmootherResult BatchSmoother::SolveOrdered(const Rig& rig, const OfsLog& log,
                                                const std::vector<CameraFix>& fixes) const {
  const BatchSmootherOptions& o = options_;
  const auto t_build_start = std::chrono::steady_clock::now();
  BatchSmootherResult result;
  const int n_epochs = static_cast<int>(log.epochs.size());
  const int n_sensors = static_cast<int>(rig.sensors.size());
  result.epochs = n_epochs;
  std::vector<double> t(n_epochs);
  for (int k = 0; k < n_epochs; ++k) t[k] = log.epochs[k].t;
  const double t_first = t.front(), t_last = t.back();

  const double count_sigma = o.count_sigma > 0.0 ? o.count_sigma : rig.count_sigma;
  CheckPositive(count_sigma, "smoother", "count_sigma (rig noise.count_sigma)");

  // --- parameter blocks ---
  // The initial guess integrates the readings the graph uses: saturated readings (when dropped)
  // and dropped low-SQUAL readings are left out of it too. A 2 s burst of saturated readings
  // of one sensor integrated into the guess turned it by 180 deg, and the solve from there
  // ended in a wrong minimum (docs/reliability.md, fault "saturation 2 s").
  auto excluded = [&o](const OfsReading& r) {
    return (o.drop_saturated && IsSaturated(r)) ||
           (o.squal_min > 0 && r.squal >= 0 && r.squal < o.squal_min &&
            o.squal_action == SqualAction::kDrop);
  };
  bool any_excluded = false;
  for (const OfsEpoch& e : log.epochs)
    for (const OfsReading& r : e.readings) any_excluded = any_excluded || (r.valid && excluded(r));
  std::vector<SE2d> guess;
  if (any_excluded) {
    OfsLog used = log;
    for (OfsEpoch& e : used.epochs)
      for (OfsReading& r : e.readings)
        if (r.valid && excluded(r)) r.valid = false;
    guess = DeadReckoningGuess(rig, used, fixes, o.initial_pose_GB);
  } else {
    guess = DeadReckoningGuess(rig, log, fixes, o.initial_pose_GB);
  }
  std::vector<std::array<double, 3>> poses(n_epochs);
  for (int k = 0; k < n_epochs; ++k) guess[k].ToArray(poses[k].data());

  const bool use_b = HasAdditive(o.bias_model);
  const bool use_s = HasScale(o.bias_model);
  const int n_nodes =
      o.bias_dt_s > 0.0 ? static_cast<int>(std::floor((t_last - t_first) / o.bias_dt_s)) + 1 : 1;
  // Node j of sensor i at index j * n_sensors + i; zero initial bias.
  std::vector<std::array<double, 2>> b_nodes(use_b ? n_nodes * n_sensors : 0, {0.0, 0.0});
  std::vector<std::array<double, 2>> s_nodes(use_s ? n_nodes * n_sensors : 0, {0.0, 0.0});
  auto node_of = [&](double tk) {
    if (o.bias_dt_s <= 0.0) return 0;
    // Zero-order hold: the node at or before tk (the epoch that ends the reading's interval);
    // the small epsilon keeps an epoch that lands on a node time on that node.
    const int j = static_cast<int>(std::floor((tk - t_first) / o.bias_dt_s + 1e-9));
    return std::clamp(j, 0, n_nodes - 1);
  };

  // The problem owns nothing: with TAKE_OWNERSHIP Ceres keeps a hash map entry per cost
  // function (1.4 M on the 1-hour log) to delete each once; the cost functions live in
  // cost_functions (declared before the problem, so they outlive it).
  std::vector<std::unique_ptr<ceres::CostFunction>> cost_functions;
  {
    const size_t n_ofs = static_cast<size_t>(n_epochs) * n_sensors;
    cost_functions.reserve(n_ofs + n_epochs + fixes.size() + 2 * n_nodes * n_sensors + 8);
  }
  auto own = [&cost_functions](ceres::CostFunction* c) {
    cost_functions.emplace_back(c);
    return c;
  };
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  factors::Se2Manifold se2_manifold;
  for (auto& p : poses) problem.AddParameterBlock(p.data(), 3, &se2_manifold);

  const std::unique_ptr<ceres::LossFunction> ofs_loss = MakeLoss(o.ofs_loss, o.ofs_loss_scale);
  const std::unique_ptr<ceres::LossFunction> camera_loss =
      MakeLoss(o.camera_loss, o.camera_loss_scale);

  std::vector<TypeBlocks> ofs_blocks(n_sensors);
  for (int i = 0; i < n_sensors; ++i) {
    ofs_blocks[i].type = "ofs/" + (rig.sensors[i].name.empty() ? std::to_string(i)
                                                                 : rig.sensors[i].name);
    ofs_blocks[i].dof = 2;
    ofs_blocks[i].outlier_scale = o.ofs_loss_scale;
  }
  TypeBlocks camera_blocks{"camera", 3, o.camera_loss_scale, {}, {}};
  TypeBlocks motion_blocks{"motion", 3, -1.0, {}, {}};
  TypeBlocks prior_blocks{"pose_prior", 3, -1.0, {}, {}};
  TypeBlocks bias_rw_blocks{"bias_rw", 2, -1.0, {}, {}};
  TypeBlocks bias_prior_blocks{"bias_prior", 2, -1.0, {}, {}};

  // --- OFS count factors: epoch k's reading covers (t_k-1, t_k]; epoch 0's is ignored ---
  for (TypeBlocks& tb : ofs_blocks) tb.ids.reserve(n_epochs);
  motion_blocks.ids.reserve(n_epochs);
  const Eigen::Matrix2d sqrt_info_nominal = Eigen::Matrix2d::Identity() / count_sigma;
  for (int k = 1; k < n_epochs; ++k) {
    const double dt = t[k] - t[k - 1];
    const int j = node_of(t[k]);
    for (int i = 0; i < n_sensors; ++i) {
      const OfsReading& r = log.epochs[k].readings[i];
      if (!r.valid) {
        ++result.readings_empty;
        continue;
      }
      if (o.drop_saturated && IsSaturated(r)) {
        ++result.readings_saturated;
        continue;
      }
      Eigen::Matrix2d sqrt_info = sqrt_info_nominal;
      if (o.squal_min > 0 && r.squal >= 0 && r.squal < o.squal_min) {
        ++result.readings_squal;
        if (o.squal_action == SqualAction::kDrop) continue;
        sqrt_info /= o.squal_sigma_factor;
      }
      ++result.readings_used;
      ceres::CostFunction* cost = own(factors::OfsCountFactor::Create(
          o.bias_model, rig.sensors[i], Eigen::Vector2d(r.dx, r.dy), dt, sqrt_info));
      std::array<double*, 4> blocks{poses[k - 1].data(), poses[k].data(), nullptr, nullptr};
      int n_blocks = 2;
      if (use_b) blocks[n_blocks++] = b_nodes[j * n_sensors + i].data();
      if (use_s) blocks[n_blocks++] = s_nodes[j * n_sensors + i].data();
      ofs_blocks[i].ids.push_back(
          problem.AddResidualBlock(cost, ofs_loss.get(), blocks.data(), n_blocks));
    }
  }

  // --- camera factors ---
  // Per camera block (parallel to camera_blocks.ids): its cost function, parameters and fix.
  std::vector<std::pair<ceres::CostFunction*, std::vector<double*>>> camera_cost;
  std::vector<int> camera_fix;
  int warned = 0;
  constexpr int kMaxWarnings = 10;
  for (size_t f = 0; f < fixes.size(); ++f) {
    const CameraFix& fix = fixes[f];
    if (!(fix.t >= t_first && fix.t <= t_last)) {
      ++result.fixes_rejected;
      if (warned++ < kMaxWarnings) {
        std::ostringstream w;
        w.precision(17);
        w << "camera fix " << f << " at t=" << fix.t << " is outside the OFS log [" << t_first
          << ", " << t_last << "]: rejected";
        result.warnings.push_back(w.str());
      }
      continue;
    }
    Eigen::Matrix3d sqrt_info;
    try {
      sqrt_info = factors::SqrtInformation<3>(CameraFixCovariance(rig, fix));
    } catch (const std::invalid_argument&) {
      throw InputError("camera fix " + std::to_string(f) + ": covariance not positive definite");
    }
    const Eigen::Vector3d z(fix.T_GB.x(), fix.T_GB.y(), fix.T_GB.yaw());
    const int k = n_epochs > 1 ? IntervalIndex(t, fix.t) : 0;
    ceres::CostFunction* cost = nullptr;
    std::vector<double*> params;
    if (n_epochs == 1 || std::abs(fix.t - t[k]) <= kSnapTolS) {
      cost = own(factors::CameraPoseFactor::Create(z, sqrt_info));
      params = {poses[k].data()};
    } else if (std::abs(fix.t - t[k + 1]) <= kSnapTolS) {
      cost = own(factors::CameraPoseFactor::Create(z, sqrt_info));
      params = {poses[k + 1].data()};
    } else {
      const double s = (fix.t - t[k]) / (t[k + 1] - t[k]);
      cost = own(factors::InterpolatedCameraPoseFactor::Create(z, s, sqrt_info));
      params = {poses[k].data(), poses[k + 1].data()};
    }
    camera_blocks.ids.push_back(problem.AddResidualBlock(cost, camera_loss.get(), params));
    camera_cost.push_back({cost, params});
    camera_fix.push_back(static_cast<int>(f));
    ++result.fixes_used;
  }
  if (result.fixes_rejected > kMaxWarnings) {
    result.warnings.push_back(std::to_string(result.fixes_rejected - kMaxWarnings) +
                              " more camera fixes outside the OFS log rejected");
  }

  // --- motion smoothness ---
  if (o.motion_sigma_xy > 0.0) {
    for (int k = 0; k + 2 < n_epochs; ++k) {
      motion_blocks.ids.push_back(problem.AddResidualBlock(
          own(factors::MotionSmoothnessFactor::Create(t[k + 1] - t[k], t[k + 2] - t[k + 1],
                                                      o.motion_sigma_xy, o.motion_sigma_yaw)),
          nullptr, poses[k].data(), poses[k + 1].data(), poses[k + 2].data()));
    }
  }

  // --- first pose prior ---
  {
    Eigen::Vector3d mean(poses[0][0], poses[0][1], poses[0][2]);
    Eigen::Vector3d sigma(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw);
    if (o.initial_pose_GB) {
      mean = *o.initial_pose_GB;
      sigma << o.initial_pose_sigma_xy, o.initial_pose_sigma_xy, o.initial_pose_sigma_yaw;
    }
    prior_blocks.ids.push_back(problem.AddResidualBlock(
        own(factors::PosePriorFactor::Create(mean,
                                             factors::SqrtInformationFromSigmas<3>(sigma))),
        nullptr, poses[0].data()));
  }

  // --- bias priors and random walks ---
  const double bias_rw_dt = o.bias_dt_s > 0.0 ? o.bias_dt_s : 1.0;
  auto add_bias_chain = [&](std::vector<std::array<double, 2>>& nodes, double prior_sigma,
                            double rw_sigma) {
    for (int i = 0; i < n_sensors; ++i) {
      bias_prior_blocks.ids.push_back(problem.AddResidualBlock(
          own(factors::BiasPriorFactor::Create(prior_sigma)), nullptr, nodes[i].data()));
      for (int j = 0; j + 1 < n_nodes; ++j) {
        bias_rw_blocks.ids.push_back(problem.AddResidualBlock(
            own(factors::BiasRandomWalkFactor::Create(rw_sigma, bias_rw_dt)), nullptr,
            nodes[j * n_sensors + i].data(), nodes[(j + 1) * n_sensors + i].data()));
      }
    }
  };
  if (use_b) add_bias_chain(b_nodes, o.bias_prior_sigma_additive, o.bias_rw_sigma_additive);
  if (use_s) add_bias_chain(s_nodes, o.bias_prior_sigma_scale, o.bias_rw_sigma_scale);

  // --- solve ---
  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver_options.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                            : ceres::EIGEN_SPARSE;
  solver_options.max_num_iterations = o.max_iterations;
  solver_options.function_tolerance = o.function_tolerance;
  solver_options.num_threads = o.num_threads;
  solver_options.use_inner_iterations = false;
  std::shared_ptr<ceres::ParameterBlockOrdering> ordering;
  if (o.time_ordering) {
    ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    int group = 0;
    int next_node = 0;  // first bias node not yet placed
    for (int k = 0; k < n_epochs; ++k) {
      ordering->AddElementToGroup(poses[k].data(), group++);
      const int last_node_used = k + 1 < n_epochs ? node_of(t[k + 1]) - 1 : n_nodes - 1;
      for (; next_node <= last_node_used; ++next_node) {
        for (int i = 0; i < n_sensors; ++i) {
          if (use_b) ordering->AddElementToGroup(b_nodes[next_node * n_sensors + i].data(), group);
          if (use_s) ordering->AddElementToGroup(s_nodes[next_node * n_sensors + i].data(), group);
        }
        ++group;
      }
    }
    solver_options.linear_solver_ordering = ordering;
  }
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  std::unique_ptr<ProgressCallback> progress;
  if (o.progress != nullptr) {
    progress = std::make_unique<ProgressCallback>(o.progress);
    solver_options.callbacks.push_back(progress.get());
  }
  ceres::Solver::Summary summary;
  result.solver.build_time_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_build_start).count();
  ceres::Solve(solver_options, &problem, &summary);
  result.solver.iterations = static_cast<int>(summary.iterations.size()) - 1;
  result.solver.solve_time_s = summary.total_time_in_seconds;
  result.solver.initial_cost = summary.initial_cost;
  result.solver.final_cost = summary.final_cost;
  result.solver.usable = summary.IsSolutionUsable();
  result.solver.termination = summary.message;

  // --- camera gate (BatchSmootherOptions::camera_gate_sigma) ---
  // A robust loss only bounds an outlier's pull (Huber: linear in |r|); a gross outlier at
  // 20-80 sigma still bends the trajectory around it. After the solve, fixes whose whitened
  // |r| exceeds the gate are taken out and the problem is solved again from there, until no
  // fix exceeds it (at most 3 rounds, at most half of the fixes).
  for (int round = 0; o.camera_gate_sigma > 0.0 && round < 3 && result.solver.usable;
       ++round) {
    const double gate2 = o.camera_gate_sigma * o.camera_gate_sigma;
    std::vector<size_t> over;
    for (size_t b = 0; b < camera_blocks.ids.size(); ++b) {
      double cost = 0.0;
      problem.EvaluateResidualBlock(camera_blocks.ids[b], false, &cost, nullptr, nullptr);
      if (2.0 * cost > gate2) over.push_back(b);
    }
    if (over.empty()) break;
    const size_t total = camera_blocks.ids.size() + camera_blocks.removed.size();
    if (2 * (camera_blocks.removed.size() + over.size()) > total) {
      result.warnings.push_back("camera gate: " + std::to_string(over.size()) +
                                " more fixes beyond the gate (camera_gate_sigma) would leave fewer than half of the fixes: not gated");
      break;
    }
    for (auto it = over.rbegin(); it != over.rend(); ++it) {
      const size_t b = *it;
      problem.RemoveResidualBlock(camera_blocks.ids[b]);
      camera_blocks.removed.push_back(camera_cost[b]);
      result.camera_gated_fixes.push_back(camera_fix[b]);
      camera_blocks.ids.erase(camera_blocks.ids.begin() + b);
      camera_cost.erase(camera_cost.begin() + b);
      camera_fix.erase(camera_fix.begin() + b);
    }
    ceres::Solver::Summary again;
    ceres::Solve(solver_options, &problem, &again);
    result.solver.iterations += static_cast<int>(again.iterations.size()) - 1;
    result.solver.solve_time_s += again.total_time_in_seconds;
    result.solver.final_cost = again.final_cost;
    result.solver.usable = again.IsSolutionUsable();
    result.solver.termination = again.message;
  }
  std::sort(result.camera_gated_fixes.begin(), result.camera_gated_fixes.end());
  result.camera_gated = static_cast<int>(result.camera_gated_fixes.size());
  result.fixes_used -= result.camera_gated;
  if (result.camera_gated > 0) {
    std::ostringstream w;
    w << result.camera_gated << " camera fixes beyond " << o.camera_gate_sigma
      << " sigma after the solve left out (outliers):";
    for (size_t g = 0; g < result.camera_gated_fixes.size() && g < 20; ++g)
      w << " " << result.camera_gated_fixes[g];
    if (result.camera_gated > 20) w << " ...";
    result.warnings.push_back(w.str());
  }

  // --- residual statistics (without the robust loss) ---
  auto stats_of = [&](const TypeBlocks& tb) {
    FactorStats st;
    st.type = tb.type;
    st.dof = tb.dof;
    st.count = static_cast<int>(tb.ids.size());
    std::array<double, 3> r{};
    for (ceres::ResidualBlockId id : tb.ids) {
      double cost = 0.0;
      problem.EvaluateResidualBlock(id, false, &cost, r.data(), nullptr);
      const double chi2 = 2.0 * cost;
      st.chi2 += chi2;
      if (tb.outlier_scale > 0.0 && chi2 > tb.outlier_scale * tb.outlier_scale) ++st.outliers;
    }
    for (const auto& [cost_fn, params] : tb.removed) {
      std::array<double, 3> res{};
      cost_fn->Evaluate(params.data(), res.data(), nullptr);
      double chi2 = 0.0;
      for (int d = 0; d < tb.dof; ++d) chi2 += res[d] * res[d];
      ++st.count;
      st.chi2 += chi2;
      if (tb.outlier_scale > 0.0 && chi2 > tb.outlier_scale * tb.outlier_scale) ++st.outliers;
    }
    st.chi2_per_dof = st.count > 0 ? st.chi2 / (st.count * st.dof) : 0.0;
    return st;
  };
  FactorStats ofs_all;
  ofs_all.type = "ofs";
  ofs_all.dof = 2;
  std::vector<FactorStats> per_sensor;
  for (const TypeBlocks& tb : ofs_blocks) {
    per_sensor.push_back(stats_of(tb));
    ofs_all.count += per_sensor.back().count;
    ofs_all.chi2 += per_sensor.back().chi2;
    ofs_all.outliers += per_sensor.back().outliers;
  }
  ofs_all.chi2_per_dof = ofs_all.count > 0 ? ofs_all.chi2 / (2.0 * ofs_all.count) : 0.0;
  result.factors.push_back(ofs_all);
  for (const FactorStats& st : per_sensor) result.factors.push_back(st);
  for (const TypeBlocks* tb :
       {&camera_blocks, &motion_blocks, &prior_blocks, &bias_rw_blocks, &bias_prior_blocks}) {
    if (!tb->ids.empty()) result.factors.push_back(stats_of(*tb));
  }
  for (const FactorStats& st : result.factors) {
    if (st.type == "camera") result.camera_outliers = st.outliers;
    if (st.type == "ofs") result.ofs_outliers = st.outliers;
  }
  // Fixes that disagree with the OFS motion more than their covariance allows, all of them a
  // little (not a few gross outliers): a camera clock offset, wrong camera sigmas or a wrong
  // rig. chi2/dof of the inliers; at 1 Hz on the simulator's runs it is 0.3-0.6.
  {
    double chi2 = 0.0;
    int n = 0;
    for (ceres::ResidualBlockId id : camera_blocks.ids) {
      double cost = 0.0;
      problem.EvaluateResidualBlock(id, false, &cost, nullptr, nullptr);
      chi2 += 2.0 * cost;
      ++n;
    }
    result.camera_chi2_per_dof = n > 0 ? chi2 / (3.0 * n) : 0.0;
    if (n >= 10 && result.camera_chi2_per_dof > o.camera_chi2_warn) {
      std::ostringstream w;
      w.precision(3);
      w << "camera residuals chi2/dof " << result.camera_chi2_per_dof << " over " << n
        << " fixes (> " << o.camera_chi2_warn
        << "): the fixes disagree with the OFS motion; check the camera clock offset "
           "(frames.csv t), the camera sigmas and the rig";
      result.warnings.push_back(w.str());
    }
  }
  // Camera clock offset: a fix stamped delta late shows the pose of t - delta, so its residual
  // e = z - p(t) ~ -v_G(t) delta. Weighted least squares of e on -v over the fixes used, with
  // the fixes' information: delta and its sd. After the solve the trajectory has partly
  // followed the fixes, so |delta| is an underestimate; the sd tells whether it is significant.
  {
    double num = 0.0, den = 0.0, max_gap = 0.0, gap_from = t_first;
    std::vector<double> used_t;
    for (size_t b = 0; b < camera_fix.size(); ++b) {
      const CameraFix& fix = fixes[camera_fix[b]];
      used_t.push_back(fix.t);
      if (n_epochs < 2) continue;
      const int k = IntervalIndex(t, fix.t);
      const double dt = t[k + 1] - t[k];
      const double sk = std::clamp((fix.t - t[k]) / dt, 0.0, 1.0);
      const SE2d a = SE2d::FromArray(poses[k].data()), c = SE2d::FromArray(poses[k + 1].data());
      const SE2d p = Interpolate(a, c, sk);
      const Eigen::Vector3d v((c.x() - a.x()) / dt, (c.y() - a.y()) / dt,
                              WrapAngle(c.yaw() - a.yaw()) / dt);
      const Eigen::Vector3d e(fix.T_GB.x() - p.x(), fix.T_GB.y() - p.y(),
                              WrapAngle(fix.T_GB.yaw() - p.yaw()));
      const Eigen::Matrix3d W = CameraFixCovariance(rig, fix).inverse();
      num += -v.dot(W * e);
      den += v.dot(W * v);
    }
    if (den > 0.0 && camera_fix.size() >= 10) {
      result.camera_time_offset_s = num / den;
      result.camera_time_offset_sd_s = 1.0 / std::sqrt(den);
      const double z = std::abs(result.camera_time_offset_s) / result.camera_time_offset_sd_s;
      if (z > o.camera_offset_warn_sigma) {
        std::ostringstream w;
        w.precision(3);
        w << "camera fixes lag the OFS motion by " << 1e3 * result.camera_time_offset_s
          << " ms (sd " << 1e3 * result.camera_time_offset_sd_s << " ms, " << z
          << " sigma; an underestimate): check the camera clock offset (frames.csv t)";
        result.warnings.push_back(w.str());
      }
    }
    std::sort(used_t.begin(), used_t.end());
    double prev = t_first;
    for (double tf : used_t) {
      if (tf - prev > max_gap) {
        max_gap = tf - prev;
        gap_from = prev;
      }
      prev = tf;
    }
    if (t_last - prev > max_gap) {
      max_gap = t_last - prev;
      gap_from = prev;
    }
    result.max_fix_gap_s = max_gap;
    if (used_t.size() >= 2) {
      std::vector<double> gaps;
      for (size_t j = 1; j < used_t.size(); ++j) gaps.push_back(used_t[j] - used_t[j - 1]);
      std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
      const double median = gaps[gaps.size() / 2];
      if (max_gap > 5.0 * median && max_gap > 2.0) {
        std::ostringstream w;
        w.precision(4);
        w << "no camera fix for " << max_gap << " s (t " << gap_from << " to "
          << gap_from + max_gap << "; median interval " << median
          << " s): the pose there is dead reckoning with the estimated biases";
        result.warnings.push_back(w.str());
      }
    }
  }
  // OFS gaps: epochs where no sensor reading entered the graph (the motion model and the fixes
  // carry the pose there).
  {
    std::vector<char> has(n_epochs, 0);
    for (int k = 1; k < n_epochs; ++k) {
      for (int i = 0; i < n_sensors && !has[k]; ++i) {
        const OfsReading& r = log.epochs[k].readings[i];
        const bool sat = o.drop_saturated && IsSaturated(r);
        const bool low = o.squal_min > 0 && r.squal >= 0 && r.squal < o.squal_min &&
                         o.squal_action == SqualAction::kDrop;
        has[k] = r.valid && !sat && !low;
      }
    }
    double gap_s = 0.0;
    for (int k = 1; k < n_epochs; ++k) {
      if (has[k]) continue;
      ++result.epochs_no_reading;
      gap_s += t[k] - t[k - 1];
    }
    if (result.epochs_no_reading > 0) {
      std::ostringstream w;
      w.precision(3);
      w << result.epochs_no_reading << " OFS epochs (" << gap_s
        << " s) without any usable reading: the pose there comes from the motion model and "
           "the camera fixes only";
      result.warnings.push_back(w.str());
    }
  }

  // --- marginal covariances (see BatchSmootherOptions::covariance) ---
  std::vector<Eigen::Matrix3d> pose_cov;
  std::vector<Eigen::Matrix2d> b_cov, s_cov;
  if (o.covariance) {
    const auto t_start = std::chrono::steady_clock::now();
    std::vector<double*> blocks;
    std::vector<int> sizes;
    blocks.reserve(poses.size() + b_nodes.size() + s_nodes.size());
    for (auto& p : poses) {
      blocks.push_back(p.data());
      sizes.push_back(3);
    }
    for (auto* nodes : {&b_nodes, &s_nodes}) {
      for (auto& u : *nodes) {
        blocks.push_back(u.data());
        sizes.push_back(2);
      }
    }
    std::vector<Eigen::MatrixXd> cov;
    if (o.covariance_use_ceres) {
      ceres::Covariance::Options cov_options;
      cov_options.algorithm_type = ceres::SPARSE_QR;
      cov_options.sparse_linear_algebra_library_type =
          ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)
              ? ceres::SUITE_SPARSE
              : ceres::EIGEN_SPARSE;
      cov_options.num_threads = o.num_threads;
      cov_options.apply_loss_function = true;
      ceres::Covariance covariance(cov_options);
      std::vector<std::pair<const double*, const double*>> pairs;
      for (double* p : blocks) pairs.emplace_back(p, p);
      if (covariance.Compute(pairs, &problem)) {
        result.covariance_ok = true;
        cov.resize(blocks.size());
        for (size_t i = 0; i < blocks.size(); ++i) {
          Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> c(sizes[i],
                                                                                   sizes[i]);
          covariance.GetCovarianceBlockInTangentSpace(blocks[i], blocks[i], c.data());
          cov[i] = c;
        }
      }
    } else {
      result.covariance_ok = MarginalCovariances(problem, blocks, sizes, o.num_threads, &cov);
    }
    if (result.covariance_ok) {
      size_t i = 0;
      pose_cov.resize(poses.size());
      for (auto& c : pose_cov) c = cov[i++];
      b_cov.resize(b_nodes.size());
      for (auto& c : b_cov) c = cov[i++];
      s_cov.resize(s_nodes.size());
      for (auto& c : s_cov) c = cov[i++];
    } else {
      result.warnings.push_back(
          "covariance: the Hessian is singular or the computation failed; no covariance");
    }
    result.solver.covariance_time_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  }

  // --- outputs ---
  Trajectory& traj = result.trajectory;
  traj.has_vel = true;
  traj.has_cov = result.covariance_ok;
  traj.points.resize(n_epochs);
  std::vector<Eigen::Vector3d> interval_vel(std::max(0, n_epochs - 1));
  for (int k = 0; k + 1 < n_epochs; ++k) {
    const SE2d a = SE2d::FromArray(poses[k].data()), b = SE2d::FromArray(poses[k + 1].data());
    interval_vel[k] = a.Between(b).Log() / (t[k + 1] - t[k]);
  }
  for (int k = 0; k < n_epochs; ++k) {
    TrajectoryPoint& p = traj.points[k];
    p.t = t[k];
    p.T_GB = SE2d::FromArray(poses[k].data());
    if (result.covariance_ok) p.cov = pose_cov[k];
    // Constant body twist per interval: the body velocity at an epoch is the mean of the two
    // intervals it joins (one at the ends).
    if (n_epochs > 1) {
      if (k == 0) {
        p.vel_B = interval_vel.front();
      } else if (k == n_epochs - 1) {
        p.vel_B = interval_vel.back();
      } else {
        p.vel_B = 0.5 * (interval_vel[k - 1] + interval_vel[k]);
      }
    }
  }
  if (use_b || use_s) {
    for (int j = 0; j < n_nodes; ++j) {
      for (int i = 0; i < n_sensors; ++i) {
        BiasSample bs;
        bs.t = t_first + (o.bias_dt_s > 0.0 ? j * o.bias_dt_s : 0.0);
        bs.sensor = i;
        const int idx = j * n_sensors + i;
        if (use_b) {
          bs.has_additive = true;
          bs.b << b_nodes[idx][0], b_nodes[idx][1];
        }
        if (use_s) {
          bs.has_scale = true;
          bs.s << s_nodes[idx][0], s_nodes[idx][1];
        }
        if (result.covariance_ok) {
          bs.has_sd = true;
          if (use_b) bs.sd.head<2>() = b_cov[idx].diagonal().cwiseMax(0.0).cwiseSqrt();
          if (use_s) bs.sd.tail<2>() = s_cov[idx].diagonal().cwiseMax(0.0).cwiseSqrt();
        }
        result.bias.push_back(bs);
      }
    }
  }
  return result;
}

std::string FormatSummary(const BatchSmootherResult& r) {
  std::ostringstream s;
  s.precision(4);
  s << "smooth: " << r.epochs << " epochs; " << r.readings_used << " OFS readings used ("
    << r.readings_empty << " empty, " << r.readings_squal << " low SQUAL, "
    << r.readings_saturated << " saturated); " << r.fixes_used << " camera fixes used, "
    << r.fixes_rejected << " rejected (outside the log), " << r.camera_gated
    << " gated (outliers), longest interval without a fix " << r.max_fix_gap_s
    << " s, camera clock lag estimate " << 1e3 * r.camera_time_offset_s << " +- "
    << 1e3 * r.camera_time_offset_sd_s << " ms; " << r.epochs_no_reading
    << " epochs without a reading, "
    << r.epochs_out_of_order << " out of order (left out).\n";
  s << "  factors:";
  for (const FactorStats& f : r.factors) {
    if (f.type.rfind("ofs/", 0) == 0) continue;
    s << " " << f.type << " " << f.count << " (chi2/dof " << f.chi2_per_dof;
    if (f.type == "ofs" || f.type == "camera") s << ", " << f.outliers << " outliers";
    s << ")";
  }
  s << "\n  solver: " << r.solver.iterations << " iterations, " << r.solver.solve_time_s
    << " s, cost " << r.solver.initial_cost << " -> " << r.solver.final_cost << " ("
    << r.solver.termination << ")";
  if (r.covariance_ok) s << "; covariance " << r.solver.covariance_time_s << " s";
  s << "\n  outliers down-weighted by the robust loss: " << r.camera_outliers << " camera, "
    << r.ofs_outliers << " OFS.\n";
  return s.str();
}

}  // namespace ofsfuse::graph
