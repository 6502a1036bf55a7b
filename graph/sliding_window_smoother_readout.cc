// The sliding-window smoother's read-outs (graph/sliding_window_smoother.h): the newest pose and
// bias, the window's poses and bias nodes.
#include "graph/graph_builder.h"
#include "graph/sliding_window_smoother.h"

namespace ofsfuse::graph {

Eigen::VectorXd SlidingWindowSmoother::NewestBias() const {
  Eigen::VectorXd v = Eigen::VectorXd::Zero(propagator_.bias_size());
  if (nodes_.empty() || v.size() == 0) return v;
  const BiasNodeIds& node = nodes_.rbegin()->second;
  int k = 0;
  for (size_t i = 0; i < rig_.sensors.size(); ++i) {
    if (!node.b.empty()) {
      v.segment<2>(k) = Eigen::Map<const Eigen::Vector2d>(graph_.value(node.b[i]));
      k += 2;
    }
    if (!node.s.empty()) {
      v.segment<2>(k) = Eigen::Map<const Eigen::Vector2d>(graph_.value(node.s[i]));
      k += 2;
    }
    if (!node.k.empty()) v(k++) = graph_.value(node.k[i])[0];
  }
  return v;
}

TrajectoryPoint SlidingWindowSmoother::Newest() const {
  TrajectoryPoint p;
  if (epochs_.empty()) return p;
  const Epoch& e = epochs_.back();
  p.t = e.t;
  p.T_GB = PoseOf(e);
  p.cov = e.cov;
  p.vel_B = e.vel_B;
  return p;
}

Trajectory SlidingWindowSmoother::Window() const {
  Trajectory traj;
  traj.has_cov = true;
  traj.has_vel = true;
  for (const Epoch& e : epochs_) {
    TrajectoryPoint p;
    p.t = e.t;
    p.T_GB = PoseOf(e);
    p.cov = e.cov;
    p.vel_B = e.vel_B;
    traj.points.push_back(p);
  }
  return traj;
}

std::vector<BiasSample> SlidingWindowSmoother::WindowBias() const {
  std::vector<BiasSample> out;
  for (const auto& [j, node] : nodes_) {
    for (size_t i = 0; i < rig_.sensors.size(); ++i) {
      out.push_back(BiasSampleOf(graph_, node, static_cast<int>(i),
                                 BiasNodeTime(j, t_first_, options_.batch.bias_dt_s)));
    }
  }
  return out;
}

std::vector<double> SlidingWindowSmoother::NewestTurnLoss() const {
  std::vector<double> k;
  if (nodes_.empty()) return k;
  for (StateId id : nodes_.rbegin()->second.k) k.push_back(graph_.value(id)[0]);
  return k;
}

}  // namespace ofsfuse::graph
