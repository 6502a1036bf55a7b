#include "pipeline/online_estimator.h"

#include <cmath>
#include <cstdio>
#include <utility>

#include "core/error.h"

namespace ofsfuse::pipeline {

namespace {

// Epochs kept for re-propagation while no solution arrives (100 s at 100 Hz). A solution older
// than the oldest kept epoch is skipped (the publisher keeps dead reckoning).
constexpr size_t kMaxSince = 10000;

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

// Runs f; returns the message of what it threw, empty if nothing. An InputError (a rejected
// input: the smoother is unchanged) passes through when pass_input.
template <typename F>
std::string Catch(F&& f, bool pass_input) {
  try {
    f();
  } catch (const InputError& e) {
    if (pass_input) throw;
    return e.what();
  } catch (const std::exception& e) {
    return *e.what() != '\0' ? e.what() : "exception without a message";
  } catch (...) {
    return "unknown exception (not a std::exception)";
  }
  return {};
}

}  // namespace

OnlineEstimator::OnlineEstimator(const Rig& rig, graph::SlidingWindowOptions options,
                                 bool asynchronous, SolveHook before_solve)
    : async_(asynchronous),
      before_solve_(std::move(before_solve)),
      smoother_(std::make_unique<graph::SlidingWindowSmoother>(rig, options)),
      propagator_(rig, smoother_->options().batch),
      n_sensors_(static_cast<int>(rig.sensors.size())) {
  known_start_ = smoother_->options().batch.initial_pose_GB.has_value();
  if (async_) worker_ = std::thread(&OnlineEstimator::Worker, this);
}

OnlineEstimator::~OnlineEstimator() {
  if (worker_.joinable()) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      queue_.clear();
      stop_ = true;
    }
    cv_.notify_one();
    worker_.join();
  }
}

template <typename F>
void OnlineEstimator::RunSync(F&& f, bool pass_input) {
  const std::string failure = Catch(std::forward<F>(f), pass_input);
  if (!failure.empty()) {
    std::lock_guard<std::mutex> lock(mutex_);
    failure_ = failure;
  }
  ThrowIfFailed();
}

void OnlineEstimator::ThrowIfFailed() {
  std::string failure;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    failure = failure_;
  }
  if (failure.empty()) return;
  throw SolverError(failure);
}

TrajectoryPoint OnlineEstimator::AddEpoch(const OfsEpoch& e) {
  if (!async_) {
    ThrowIfFailed();
    TrajectoryPoint p;
    RunSync([&] { p = smoother_->AddEpoch(e); }, true);
    last_aligned_ = known_start_ || smoother_->stats().fixes_used > 0;
    return p;
  }
  if (finished_) throw std::logic_error("OnlineEstimator::AddEpoch after Finish");
  if (static_cast<int>(e.readings.size()) != n_sensors_) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) + " has " +
                     std::to_string(e.readings.size()) + " sensors, the rig " +
                     std::to_string(n_sensors_));
  }
  if (!std::isfinite(e.t) || (have_last_t_ && !(e.t > last_t_))) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) +
                     " is not after the previous epoch (time jump backwards)");
  }
  have_last_t_ = true;
  last_t_ = e.t;
  // A solution from the worker: restart from it and re-propagate the epochs given since.
  Solution s;
  bool fresh = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (have_solution_) {
      s = std::move(solution_);
      have_solution_ = false;
      fresh = true;
    }
  }
  if (fresh && s.seq > applied_seq_ && (since_.empty() || since_.front().first <= s.seq + 1)) {
    while (!since_.empty() && since_.front().first <= s.seq) since_.pop_front();
    state_ = std::move(s.state);
    state_aligned_ = s.aligned;
    applied_seq_ = s.seq;
    for (const auto& [seq, epoch] : since_) {
      propagator_.Propagate(epoch, &state_);
      ++repropagated_;
    }
    ++solutions_applied_;
  }
  ++seq_;
  TrajectoryPoint p;
  if (seq_ == 1) {
    const graph::BatchSmootherOptions& o = smoother_->options().batch;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    Eigen::Vector3d sigma(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw);
    if (o.initial_pose_GB) {
      mean = *o.initial_pose_GB;
      sigma << o.initial_pose_sigma_xy, o.initial_pose_sigma_xy, o.initial_pose_sigma_yaw;
    }
    state_ = propagator_.Initial(e.t, mean, sigma, &e);
    p.t = e.t;
    p.T_GB = state_.T_GB;
    p.cov = state_.cov;
    p.vel_B = state_.vel_B;
  } else {
    p = propagator_.Propagate(e, &state_);
  }
  last_aligned_ = known_start_ || state_aligned_;
  since_.emplace_back(seq_, e);
  if (since_.size() > kMaxSince) since_.pop_front();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (failure_.empty()) queue_.emplace_back(e);  // else the worker has stopped
  }
  cv_.notify_one();
  return p;
}

void OnlineEstimator::AfterPublish() {
  ThrowIfFailed();
  if (async_ || finished_ || !smoother_->SolveDue()) return;
  RunSync([&] { Solve(false); }, false);
}

graph::FixStatus OnlineEstimator::AddFix(const CameraFix& fix) {
  ThrowIfFailed();
  if (!async_) {
    graph::FixStatus status = graph::FixStatus::kPending;
    RunSync([&] { status = smoother_->AddFix(fix); }, true);
    return status;
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (failure_.empty()) queue_.emplace_back(fix);
  }
  cv_.notify_one();
  return graph::FixStatus::kPending;
}

std::vector<TrajectoryPoint> OnlineEstimator::TakeFinal() {
  if (!async_) return smoother_->TakeFinal();
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<TrajectoryPoint> out;
  out.swap(final_);
  return out;
}

std::vector<std::string> OnlineEstimator::TakeWarnings() {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::string> out;
  out.swap(warnings_);
  return out;
}

std::vector<graph::SolveReport> OnlineEstimator::solves() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return solves_;
}

void OnlineEstimator::Finish() {
  if (!finished_) {
    if (!async_) {
      finished_ = true;
      ThrowIfFailed();
      RunSync([&] { Solve(true); }, false);
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      finished_ = true;
      stop_ = true;
    }
    cv_.notify_one();
    worker_.join();
  }
  ThrowIfFailed();
}

void OnlineEstimator::WaitIdle() {
  if (!async_) return;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    idle_cv_.wait(lock, [&] { return (queue_.empty() && !busy_) || stop_ || !failure_.empty(); });
  }
  ThrowIfFailed();
}

void OnlineEstimator::Solve(bool final) {
  int index = 0;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    index = static_cast<int>(solves_.size());
  }
  if (before_solve_) before_solve_(index);
  graph::SolveReport report = final ? smoother_->Finish() : smoother_->Solve();
  std::lock_guard<std::mutex> lock(mutex_);
  solves_.push_back(report);
}

void OnlineEstimator::Solved() {
  Solution s{smoother_->Propagation(), worker_seq_, smoother_->stats().fixes_used > 0};
  std::lock_guard<std::mutex> lock(mutex_);
  solution_ = std::move(s);
  have_solution_ = true;
}

std::string OnlineEstimator::Process(const Item& item) {
  if (const OfsEpoch* e = std::get_if<OfsEpoch>(&item)) {
    try {
      smoother_->AddEpoch(*e);
    } catch (const InputError& ex) {
      return std::string(ex.what()) + " (skipped)";
    }
    ++worker_seq_;
    if (smoother_->SolveDue()) {
      Solve(false);
      Solved();
    }
    return {};
  }
  const CameraFix& f = std::get<CameraFix>(item);
  graph::FixStatus status = graph::FixStatus::kPending;
  try {
    status = smoother_->AddFix(f);
  } catch (const InputError& ex) {
    return std::string(ex.what()) + " (skipped)";
  }
  if (status == graph::FixStatus::kRejectedOld) {
    return "camera fix at t=" + Num(f.t) +
           " is older than the window (or outside the OFS stream): rejected";
  }
  return {};
}

void OnlineEstimator::Worker() {
  for (;;) {
    Item item;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] { return !queue_.empty() || stop_; });
      if (queue_.empty()) break;  // stop_ and everything processed
      item = std::move(queue_.front());
      queue_.pop_front();
      busy_ = true;
    }
    std::string warning;
    const std::string failure = Catch([&] { warning = Process(item); }, false);
    std::vector<TrajectoryPoint> fin = smoother_->TakeFinal();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      final_.insert(final_.end(), fin.begin(), fin.end());
      if (!warning.empty()) warnings_.push_back(std::move(warning));
      if (!failure.empty()) {
        failure_ = failure;
        queue_.clear();
      }
      busy_ = false;
    }
    idle_cv_.notify_all();
    if (!failure.empty()) return;  // no final solve: the smoother's state is unknown
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!finished_) return;  // destroyed without Finish()
  }
  const std::string failure = Catch([&] { Solve(true); }, false);
  std::vector<TrajectoryPoint> fin = smoother_->TakeFinal();
  std::lock_guard<std::mutex> lock(mutex_);
  final_.insert(final_.end(), fin.begin(), fin.end());
  if (!failure.empty()) failure_ = failure;
}

}  // namespace ofsfuse::pipeline
