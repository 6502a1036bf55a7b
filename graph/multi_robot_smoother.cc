#include "graph/multi_robot_smoother.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <sstream>
#include <tuple>

#include "core/error.h"
#include "factors/camera_correction_prior_factor.h"
#include "factors/shared_camera_fix_factor.h"
#include "factors/sqrt_information.h"
#include "graph/batch_steps.h"
#include "graph/factor_graph.h"
#include "graph/graph_builder.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::graph {
namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// One robot's part of the store (the ids batch::BatchGraph keeps for one robot).
struct RobotGraph {
  std::unique_ptr<GraphBuilder> builder;
  std::vector<double> t;
  std::vector<StateId> pose;
  std::vector<BiasNodeIds> nodes;
  std::vector<int64_t> node_index;
  std::vector<std::vector<StateId>> remainders;  // count_noise quantised: per epoch
  double bias_dt_s = 0.0;
  int node_of(double tk) const {
    const int64_t j = BiasNodeIndex(tk, t.front(), bias_dt_s);
    const auto it = std::upper_bound(node_index.begin(), node_index.end(), j);
    return std::max(0, static_cast<int>(it - node_index.begin()) - 1);
  }
};

// The robot's poses (at the dead-reckoning guess bent onto its fixes), bias nodes, OFS count,
// gap and motion factors and first-pose prior, by its builder: the rules of batch::Build.
void BuildRobot(const RobotInput& in, const BatchSmootherOptions& o, FactorGraph* g,
                RobotGraph* rg) {
  const OfsLog& log = in.log;
  const int n = static_cast<int>(log.epochs.size());
  rg->builder = std::make_unique<GraphBuilder>(in.rig, o, "smoother (robot " + in.name + ")");
  const GraphBuilder& builder = *rg->builder;
  rg->bias_dt_s = o.bias_dt_s;
  for (const OfsEpoch& e : log.epochs) rg->t.push_back(e.t);
  const std::vector<SE2d> guess = DeadReckoningGuess(in.rig, log, in.fixes, o.initial_pose_GB);
  for (int k = 0; k < n; ++k) {
    double x[3];
    guess[k].ToArray(x);
    rg->pose.push_back(g->AddState(StateKind::kPose, x, rg->t[k]));
  }
  const double t_first = rg->t.front();
  const size_t n_sq = in.rig.sensors.size();
  const std::vector<int> squal_levels = SqualLevels(log.epochs, n_sq, builder.rules());
  if (o.bias_model != BiasModel::kNone) {
    for (int k = 0; k < n; ++k) {
      const int64_t j = BiasNodeIndex(rg->t[k], t_first, o.bias_dt_s);
      if (rg->node_index.empty() || rg->node_index.back() < j) rg->node_index.push_back(j);
    }
    const int n_nodes = static_cast<int>(rg->node_index.size());
    const int n_sensors = static_cast<int>(in.rig.sensors.size());
    std::vector<std::vector<double>> travelled(n_nodes, std::vector<double>(n_sensors, 0.0));
    if (o.bias_rw_sigma_scale_per_m > 0.0) {
      for (int k = 1; k < n; ++k) {
        std::vector<double>& d = travelled[rg->node_of(rg->t[k])];
        for (int i = 0; i < n_sensors; ++i) {
          d[i] += builder.ReadingDistance(log.epochs[k].readings[i], i, rg->t[k] - rg->t[k - 1],
                                          SqualLevelAt(squal_levels, k, i, n_sq));
        }
      }
    }
    for (int p = 0; p < n_nodes; ++p) {
      const int64_t j = rg->node_index[p];
      const BiasNodeIds* prev = p > 0 ? &rg->nodes[p - 1] : nullptr;
      const bool adjacent = p > 0 && j == rg->node_index[p - 1] + 1;
      const double rw_dt = p > 0 && !adjacent ? (j - rg->node_index[p - 1]) * o.bias_dt_s : 0.0;
      rg->nodes.push_back(builder.AddBiasNode(g, BiasNodeTime(j, t_first, o.bias_dt_s), prev,
                                              rw_dt, p > 0 ? &travelled[p - 1] : nullptr));
    }
  }
  ReadingTally tally;
  std::vector<int> used(n, 0);
  RemainderChain chain;  // count_noise quantised, as batch::Build
  if (builder.quantised()) rg->remainders.resize(n);
  for (int k = 1; k < n; ++k) {
    const BiasNodeIds* node = rg->nodes.empty() ? nullptr : &rg->nodes[rg->node_of(rg->t[k])];
    const int before = tally.used;
    builder.AddReadings(g, log.epochs[k], rg->t[k] - rg->t[k - 1], rg->pose[k - 1], rg->pose[k],
                        node, &tally, builder.quantised() ? &chain : nullptr,
                        squal_levels.empty() ? nullptr : squal_levels.data() + k * n_sq);
    for (const RemainderChain::Created& c : chain.created) {
      rg->remainders[c.at_start ? k - 1 : k].push_back(c.id);
    }
    chain.created.clear();
    used[k] = tally.used - before;
  }
  for (int k = 1; k < n; ++k) {
    if (builder.IsGap(rg->t[k] - rg->t[k - 1])) builder.AddGap(g, rg->pose[k - 1], rg->pose[k]);
  }
  for (int k = 0; k + 2 < n; ++k) {
    builder.AddMotion(g, rg->pose[k], rg->pose[k + 1], rg->pose[k + 2], rg->t[k + 1] - rg->t[k],
                      rg->t[k + 2] - rg->t[k + 1], used[k + 1], used[k + 2]);
  }
  builder.AddPosePrior(
      g, rg->pose[0],
      FirstPosePrior(o, Eigen::Map<const Eigen::Vector3d>(g->value(rg->pose[0]))));
}

// Index of the frame at t (within kSnapTolS), -1 when none.
int FrameAt(const std::vector<FrameCovariance>& frames, double t) {
  const auto it = std::lower_bound(frames.begin(), frames.end(), t - kSnapTolS,
                                   [](const FrameCovariance& f, double v) { return f.t < v; });
  if (it == frames.end() || std::abs(it->t - t) > kSnapTolS) return -1;
  return static_cast<int>(it - frames.begin());
}

// Camera factors of robot r: through its frame's correction (created on first use, with its
// prior) or, without a frame, the batch smoother's camera factor.
void AddRobotFixes(const RobotInput& in, const RobotGraph& rg,
                   const std::vector<FrameCovariance>& frames, FactorGraph* g,
                   std::vector<StateId>* correction,
                   MultiRobotResult* result) {
  const int n = static_cast<int>(rg.t.size());
  auto time_at = [&rg](int i) { return rg.t[i]; };
  for (size_t f = 0; f < in.fixes.size(); ++f) {
    const CameraFix& fix = in.fixes[f];
    const std::string name = "robot " + in.name + " camera fix " + std::to_string(f);
    if (!(fix.t >= rg.t.front() && fix.t <= rg.t.back())) {
      ++result->fixes_rejected;
      continue;
    }
    const int j = FrameAt(frames, fix.t);
    if (j < 0 || n < 2) {
      const FixPlacement w = PlaceFix(n, time_at, fix.t);
      rg.builder->AddFix(g, fix, w, rg.pose[w.k], w.interpolated ? rg.pose[w.k + 1] : -1,
                         static_cast<int>(f), name);
      ++result->fixes_independent;
      continue;
    }
    if ((*correction)[j] < 0) {
      const double zero[3] = {0.0, 0.0, 0.0};
      (*correction)[j] = g->AddState(StateKind::kCameraCorrection, zero, frames[j].t);
      g->AddFactor(FactorKind::kCameraCorrectionPrior,
                   std::unique_ptr<ceres::CostFunction>(factors::CameraCorrectionPriorFactor::Create(
                       factors::SqrtInformation<3>(frames[j].cov))),
                   nullptr, {(*correction)[j]}, j);
    }
    Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
    J(0, 2) = -fix.T_GB.y();
    J(1, 2) = fix.T_GB.x();
    const Cov3 own = CameraFixCovariance(in.rig, fix) - J * frames[j].cov * J.transpose();
    Eigen::Matrix3d S;
    try {
      S = factors::SqrtInformation<3>(own);
    } catch (const std::invalid_argument&) {
      std::ostringstream m;
      m.precision(17);
      m << name << " at t=" << fix.t << ": its covariance minus the frame's shared part "
        << "J Sigma_frame J^T (camera_frames.csv) is not positive definite: the shared error "
        << "is larger than the fix's own";
      throw InputError(m.str());
    }
    const FixPlacement w = PlaceFixInInterval(n, time_at, fix.t);
    const Eigen::Vector3d z(fix.T_GB.x(), fix.T_GB.y(), fix.T_GB.yaw());
    g->AddFactor(FactorKind::kCamera,
                 std::unique_ptr<ceres::CostFunction>(
                     factors::SharedCameraFixFactor::Create(z, w.s, S)),
                 rg.builder->camera_loss(), {rg.pose[w.k], rg.pose[w.k + 1], (*correction)[j]},
                 static_cast<int>(f));
    ++result->fixes_shared;
  }
}

// Poses of every robot by time (ties by robot), each pose's remainder states after it (count_noise
// quantised), each robot's bias node after the last pose that reads it, each correction before
// the first pose later than its frame, the first correction first of all: eliminating it joins
// the robots' first poses, and from there every elimination
// keeps the robots' current poses joined, so the pose pairs of one epoch are in the pattern of
// L from the first epoch on (relative covariances by the sparse inverse).
std::vector<StateId> EliminationOrder(const std::vector<RobotGraph>& rgs,
                                      const std::vector<FrameCovariance>& frames,
                                      const std::vector<StateId>& correction) {
  std::vector<std::tuple<double, int, int>> poses;
  for (size_t r = 0; r < rgs.size(); ++r) {
    for (size_t k = 0; k < rgs[r].t.size(); ++k) {
      poses.emplace_back(rgs[r].t[k], static_cast<int>(r), static_cast<int>(k));
    }
  }
  std::sort(poses.begin(), poses.end());
  std::vector<StateId> order;
  std::vector<int> next_node(rgs.size(), 0);
  size_t next_frame = 0;
  for (; next_frame < frames.size() && correction[next_frame] < 0; ++next_frame) {
  }
  if (next_frame < frames.size()) order.push_back(correction[next_frame++]);
  for (const auto& [t, r, k] : poses) {
    for (; next_frame < frames.size() && frames[next_frame].t < t; ++next_frame) {
      if (correction[next_frame] >= 0) order.push_back(correction[next_frame]);
    }
    const RobotGraph& rg = rgs[r];
    order.push_back(rg.pose[k]);
    if (!rg.remainders.empty()) {
      order.insert(order.end(), rg.remainders[k].begin(), rg.remainders[k].end());
    }
    const int n = static_cast<int>(rg.t.size());
    const int n_nodes = static_cast<int>(rg.nodes.size());
    const int last_used = k + 1 < n ? rg.node_of(rg.t[k + 1]) - 1 : n_nodes - 1;
    for (; next_node[r] <= last_used && next_node[r] < n_nodes; ++next_node[r]) {
      const BiasNodeIds& node = rg.nodes[next_node[r]];
      for (const auto* v : {&node.b, &node.s, &node.k}) order.insert(order.end(), v->begin(), v->end());
    }
  }
  for (; next_frame < frames.size(); ++next_frame) {
    if (correction[next_frame] >= 0) order.push_back(correction[next_frame]);
  }
  return order;
}

// The solve's order, sliced by the frames. Every robot's poses between two frames (its chain,
// in time order), robot after robot; then the poses the frame's shared fixes read, every
// robot's; each other state (bias nodes, the frame's correction) right after the last pose it
// shares a factor with. Eliminating one robot's chain between frames joins only its boundary
// poses and bias nodes; eliminating a frame's boundary poses and correction joins the robots'
// next boundary poses once per frame. So the fill is each robot's own chain plus one clique of
// the robots per frame, and the cost grows linearly with robots. Remainder states (count_noise
// quantised) follow their epoch's pose, as in batch::Build. (The interleaved order keeps
// every robot's current pose in one clique at every epoch, which the relative covariances need
// and the solve does not: 8x one robot's solve with 3 robots. Eigen's AMD on the state graph
// found an order of about this fill, at the cost of the graph's construction.)
std::vector<StateId> SolveOrder(const FactorGraph& g, const std::vector<RobotGraph>& rgs,
                                const std::vector<FrameCovariance>& frames,
                                const std::vector<StateId>& correction) {
  // The first frame whose fixes read each pose (their camera factors name the correction).
  std::vector<int> frame_of(g.next_state_id(), -1);
  std::vector<int> frame_index(g.next_state_id(), -1);
  for (size_t j = 0; j < frames.size(); ++j) {
    if (correction[j] >= 0) frame_index[correction[j]] = static_cast<int>(j);
  }
  const std::vector<FactorId> live = g.LiveFactors();
  for (FactorId f : live) {
    const StateList& st = g.factor(f).states;
    int j = -1;
    for (StateId s : st) j = std::max(j, frame_index[s]);
    if (j < 0) continue;
    for (StateId s : st) {
      if (g.state(s).kind == StateKind::kPose && (frame_of[s] < 0 || j < frame_of[s])) frame_of[s] = j;
    }
  }
  // Pose keys: (slice, boundary, robot, epoch). A pose before frame j's time is in slice j; a
  // boundary pose of frame j goes after the chains of slice j + 1 (they reach it from both sides).
  std::vector<std::tuple<int, int, int, int>> keys;
  for (size_t r = 0; r < rgs.size(); ++r) {
    for (size_t k = 0; k < rgs[r].t.size(); ++k) {
      const StateId p = rgs[r].pose[k];
      const int slice = static_cast<int>(
          std::upper_bound(frames.begin(), frames.end(), rgs[r].t[k],
                           [](double v, const FrameCovariance& f) { return v < f.t; }) -
          frames.begin());
      keys.emplace_back(frame_of[p] >= 0 ? frame_of[p] + 1 : slice, frame_of[p] >= 0 ? 1 : 0,
                        static_cast<int>(r), static_cast<int>(k));
    }
  }
  std::sort(keys.begin(), keys.end());
  // The chain: the poses in that order, each with its remainders after it (as batch::Build).
  std::vector<int> pos(g.next_state_id(), -1);
  std::vector<StateId> chain;
  chain.reserve(g.num_live_states());
  auto place = [&](StateId id) {
    pos[id] = static_cast<int>(chain.size());
    chain.push_back(id);
  };
  for (const auto& [slice, boundary, r, k] : keys) {
    place(rgs[r].pose[k]);
    if (!rgs[r].remainders.empty()) {
      for (StateId u : rgs[r].remainders[k]) place(u);
    }
  }
  // Every other state after the last pose (or remainder) it shares a factor with (ties by id).
  std::vector<int> after(g.next_state_id(), -1);
  for (FactorId f : live) {
    const StateList& st = g.factor(f).states;
    int last = -1;
    for (StateId s : st) last = std::max(last, pos[s]);
    for (StateId s : st) {
      if (pos[s] < 0) after[s] = std::max(after[s], last);
    }
  }
  std::vector<std::pair<int, StateId>> others;
  for (StateId s : g.LiveStates()) {
    if (pos[s] < 0) others.emplace_back(after[s] < 0 ? static_cast<int>(chain.size()) : after[s], s);
  }
  std::sort(others.begin(), others.end());
  std::vector<StateId> order;
  order.reserve(chain.size() + others.size());
  size_t o = 0;
  for (int i = 0; i <= static_cast<int>(chain.size()); ++i) {
    if (i < static_cast<int>(chain.size())) order.push_back(chain[i]);
    for (; o < others.size() && others[o].first <= i; ++o) order.push_back(others[o].second);
  }
  return order;
}

// A robot's trajectory from the store (covariance from cov by block_of when given).
Trajectory ExtractTrajectory(const FactorGraph& g, const RobotGraph& rg,
                             const std::vector<Eigen::MatrixXd>* cov,
                             const std::vector<int>& block_of) {
  Trajectory traj;
  traj.has_vel = true;
  traj.has_cov = cov != nullptr;
  const int n = static_cast<int>(rg.t.size());
  std::vector<Eigen::Vector3d> iv(n - 1);
  for (int k = 0; k + 1 < n; ++k) {
    iv[k] = IntervalVelocity(SE2d::FromArray(g.value(rg.pose[k])),
                             SE2d::FromArray(g.value(rg.pose[k + 1])), rg.t[k + 1] - rg.t[k]);
  }
  for (int k = 0; k < n; ++k) {
    TrajectoryPoint p;
    p.t = rg.t[k];
    p.T_GB = SE2d::FromArray(g.value(rg.pose[k]));
    if (cov != nullptr) p.cov = (*cov)[block_of[rg.pose[k]]];
    p.vel_B = EpochVelocity(k > 0 ? &iv[k - 1] : nullptr, k + 1 < n ? &iv[k] : nullptr);
    traj.points.push_back(p);
  }
  return traj;
}

// Relative poses at the common epochs of each ordered pair, time-major; covariance from the
// interleaved factor (cov_lm) while result->relative_has_cov.
void ExtractRelative(const FactorGraph& g, const std::vector<RobotGraph>& rgs,
                     const solver::SparseLm* cov_lm, const std::vector<int>& block_of,
                     MultiRobotResult* result) {
  struct Row {
    double t;
    int a, b, ka, kb;
  };
  std::vector<Row> rows;
  for (int a = 0; a < static_cast<int>(rgs.size()); ++a) {
    for (int b = 0; b < static_cast<int>(rgs.size()); ++b) {
      if (a == b) continue;
      const std::vector<double>&ta = rgs[a].t, &tb = rgs[b].t;
      for (size_t i = 0, j = 0; i < ta.size() && j < tb.size();) {
        if (std::abs(ta[i] - tb[j]) <= kSnapTolS) {
          rows.push_back({ta[i], a, b, static_cast<int>(i), static_cast<int>(j)});
          ++i;
          ++j;
        } else if (ta[i] < tb[j]) {
          ++i;
        } else {
          ++j;
        }
      }
    }
  }
  std::stable_sort(rows.begin(), rows.end(), [](const Row& x, const Row& y) {
    return std::tie(x.t, x.a, x.b) < std::tie(y.t, y.a, y.b);
  });
  result->relative.reserve(rows.size());
  for (const Row& row : rows) {
    const StateId ia = rgs[row.a].pose[row.ka], ib = rgs[row.b].pose[row.kb];
    Eigen::Matrix<double, 6, 6> joint = Eigen::Matrix<double, 6, 6>::Zero();
    if (result->relative_has_cov) {
      const Eigen::MatrixXd jm = cov_lm->Joint({block_of[ia], block_of[ib]});
      if (jm.rows() == 6) {
        joint = jm;
      } else {
        result->relative_has_cov = false;
        result->warnings.push_back("relative covariance: a pair of poses outside the factor's "
                                  "pattern; relative.csv without covariance");
      }
    }
    RelativePose rel = Relative(SE2d::FromArray(g.value(ia)), SE2d::FromArray(g.value(ib)), joint);
    rel.t = row.t;
    rel.from = row.a;
    rel.to = row.b;
    result->relative.push_back(rel);
  }
}

}  // namespace

RelativePose Relative(const SE2d& T_a, const SE2d& T_b, const Eigen::Matrix<double, 6, 6>& cov) {
  RelativePose rel;
  rel.T = T_a.Between(T_b);
  // d = R_a^T (p_b - p_a), yaw_b - yaw_a; first order in the additive errors of (a, b).
  const double c = std::cos(T_a.yaw()), s = std::sin(T_a.yaw());
  const Eigen::Vector2d dp = T_b.translation() - T_a.translation();
  Eigen::Matrix<double, 3, 6> J = Eigen::Matrix<double, 3, 6>::Zero();
  Eigen::Matrix2d RaT;
  RaT << c, s, -s, c;
  J.block<2, 2>(0, 0) = -RaT;
  J.block<2, 1>(0, 2) = Eigen::Vector2d(-s * dp.x() + c * dp.y(), -c * dp.x() - s * dp.y());
  J(2, 2) = -1.0;
  J.block<2, 2>(0, 3) = RaT;
  J(2, 5) = 1.0;
  rel.cov = J * cov * J.transpose();
  return rel;
}

MultiRobotResult SolveMultiRobot(const std::vector<RobotInput>& robots,
                                 const std::vector<FrameCovariance>& frames,
                                 const BatchSmootherOptions& o) {
  ValidateOptions(o);
  if (robots.size() < 2) throw InputError("multi-robot smoother: expected at least two robots");
  for (const RobotInput& r : robots) {
    if (r.log.epochs.size() < 2) {
      throw InputError("multi-robot smoother: robot " + r.name + " has fewer than two epochs");
    }
    for (size_t k = 1; k < r.log.epochs.size(); ++k) {
      if (!(r.log.epochs[k].t > r.log.epochs[k - 1].t)) {
        throw InputError("multi-robot smoother: robot " + r.name + ": OFS epoch " +
                         std::to_string(k) + " is not after the previous one");
      }
    }
  }
  for (size_t j = 1; j < frames.size(); ++j) {
    if (!(frames[j].t > frames[j - 1].t))
      throw InputError("multi-robot smoother: camera frames not increasing in t");
  }
  const auto t_build = std::chrono::steady_clock::now();
  MultiRobotResult result;
  FactorGraph g(false);
  std::vector<RobotGraph> rgs(robots.size());
  for (size_t r = 0; r < robots.size(); ++r) BuildRobot(robots[r], o, &g, &rgs[r]);
  std::vector<StateId> correction(frames.size(), -1);
  for (size_t r = 0; r < robots.size(); ++r) {
    AddRobotFixes(robots[r], rgs[r], frames, &g, &correction, &result);
  }
  const std::vector<StateId> order = EliminationOrder(rgs, frames, correction);
  const std::vector<StateId> solve_order = SolveOrder(g, rgs, frames, correction);
  result.solver.build_time_s = Seconds(t_build);

  const auto t_solve = std::chrono::steady_clock::now();
  const solver::Problem problem = g.ToProblem(solve_order, g.LiveFactors());
  solver::SparseLm lm(problem);
  solver::SparseLmOptions lo;
  lo.max_iterations = o.max_iterations;
  lo.function_tolerance = o.function_tolerance;
  lo.progress = o.progress;
  lo.progress_prefix = "smooth (robots)";
  const solver::SparseLmSummary s = lm.Solve(lo);
  batch::AddSolverSummary(s, /*first=*/true, &result.solver);
  result.solver.solve_time_s = Seconds(t_solve);
  if (s.rank_deficient) result.warnings.push_back("solver: " + s.message);

  // Covariance in the interleaved order (EliminationOrder): its own problem view and factor.
  std::unique_ptr<solver::Problem> cov_problem;
  std::unique_ptr<solver::SparseLm> cov_lm;
  std::vector<Eigen::MatrixXd> cov;
  bool have_cov = false;
  if (o.covariance) {
    const auto t_cov = std::chrono::steady_clock::now();
    cov_problem = std::make_unique<solver::Problem>(g.ToProblem(order, g.LiveFactors()));
    cov_lm = std::make_unique<solver::SparseLm>(*cov_problem);
    have_cov = cov_lm->Marginals(&cov, /*relinearize=*/true);
    if (!have_cov) {
      result.warnings.push_back("covariance: the Hessian is singular; no covariance");
    }
    result.solver.covariance_time_s = Seconds(t_cov);
  }
  std::vector<int> block_of(g.next_state_id(), -1);
  for (size_t b = 0; b < order.size(); ++b) block_of[order[b]] = static_cast<int>(b);

  for (const RobotGraph& rg : rgs) {
    result.trajectories.push_back(ExtractTrajectory(g, rg, have_cov ? &cov : nullptr, block_of));
  }
  result.relative_has_cov = have_cov;
  ExtractRelative(g, rgs, cov_lm.get(), block_of, &result);
  // The corrections.
  result.corrections.has_cov = have_cov;
  for (size_t j = 0; j < frames.size(); ++j) {
    if (correction[j] < 0) continue;
    const double* d = g.value(correction[j]);
    TrajectoryPoint p;
    p.t = frames[j].t;
    p.T_GB = SE2d(d[0], d[1], d[2]);
    if (have_cov) p.cov = cov[block_of[correction[j]]];
    result.corrections.points.push_back(p);
  }
  return result;
}

}  // namespace ofsfuse::graph
