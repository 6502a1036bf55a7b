// The online smoother behind `ofsfuse online`, synchronous or asynchronous (DESIGN.md "Online
// smoother": solving off the publishing path is allowed live; --deterministic solves
// synchronously so tests and benchmarks repeat exactly).
//
// Synchronous: the caller's thread owns the SlidingWindowSmoother; AddEpoch publishes, then
// AfterPublish() runs a due solve (after the pose is written, so that epoch is never delayed,
// but the next one waits for the solve).
// Asynchronous: a worker thread owns the smoother and receives every epoch and fix through a
// queue, in the order they were given; it solves when due and hands back the solved state
// (pose, bias, joint covariance at its newest epoch). The publishing thread keeps an
// EpochPropagator: each AddEpoch propagates at once from the latest solved state; when a new
// solution arrives it re-propagates from the solved epoch through the epochs given since. No
// epoch waits for a solve, none is dropped. The worker sees the same sequence of epochs and
// fixes as the synchronous mode, so the final (lagged) estimates are identical; only the
// published ones differ (a solution reaches the publisher some epochs later).
//
// Solver failure: any exception from the smoother (marginalization, the solve, the covariance)
// other than a rejected input (an InputError from adding an epoch or a fix) ends the
// estimation. The worker stops (items still queued are dropped, no final solve) and every
// later AfterPublish, AddFix, WaitIdle or Finish on the publishing thread throws SolverError
// naming the cause; synchronously, the solve of AfterPublish or Finish throws it, and so does
// every later call. Asynchronous AddEpoch never throws it: the publisher's dead reckoning does
// not need the worker, so the epoch in hand is still published (no longer queued).
// TakeFinal() returns the final estimates produced before the failure.
#pragma once

#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include "core/rig.h"
#include "core/types.h"
#include "graph/sliding_window_smoother.h"

namespace ofsfuse::pipeline {

// The smoother failed (the message names the cause); the estimator takes no more input.
class SolverError : public std::runtime_error {
 public:
  explicit SolverError(const std::string& what) : std::runtime_error(what) {}
};

class OnlineEstimator {
 public:
  // Tests only (fault injection): called on the solving thread before each window solve and
  // before the final one, with the number of solves done so far; an exception it throws is a
  // solver failure. Empty in production.
  using SolveHook = std::function<void(int solve_index)>;

  OnlineEstimator(const Rig& rig, graph::SlidingWindowOptions options, bool asynchronous,
                  SolveHook before_solve = {});
  ~OnlineEstimator();  // stops and joins the worker (without Finish: the window is dropped)
  OnlineEstimator(const OnlineEstimator&) = delete;
  OnlineEstimator& operator=(const OnlineEstimator&) = delete;

  // The published pose of epoch e. Throws InputError (estimator unchanged) for a wrong sensor
  // count or a t not after the previous epoch, in both modes.
  TrajectoryPoint AddEpoch(const OfsEpoch& e);
  // Synchronous: solves when due. Asynchronous: nothing (the worker does) but report a
  // failure of the worker (SolverError).
  void AfterPublish();
  // Synchronous: the smoother's status. Asynchronous: queued, kPending returned; rejections
  // are counted in stats() and reported through TakeWarnings().
  graph::FixStatus AddFix(const CameraFix& fix);
  // Final estimates that became available since the last call, in time order.
  std::vector<TrajectoryPoint> TakeFinal();
  // Messages of the worker (rejected fixes, bad fix covariances), for stderr.
  std::vector<std::string> TakeWarnings();
  // End of the stream: every queued item is processed, the final solve runs, the worker
  // joins. TakeFinal() then returns the rest. After a solver failure: joins, no final solve,
  // throws SolverError.
  void Finish();

  // Asynchronous: blocks until the worker has processed everything given so far (and posted
  // the solution of any solve that triggered). For tests that need a known hand-over point;
  // the live path never waits.
  void WaitIdle();

  bool asynchronous() const { return async_; }
  // Whether the pose the last AddEpoch returned rests on a camera fix: true once a fix has
  // aligned the window (synchronous: the smoother has used a fix; asynchronous: the solution it
  // was propagated from had one), or from the start when the options give initial_pose_GB.
  // Before, it is dead reckoning from the start prior (prior_sigma_xy: metres off).
  bool aligned() const { return last_aligned_; }
  // Valid after Finish() (or at any time in the synchronous mode).
  const graph::OnlineStats& stats() const { return smoother_->stats(); }
  // The reports of the solves so far (a copy: the worker appends to them).
  std::vector<graph::SolveReport> solves() const;
  // Immutable after construction.
  const graph::SlidingWindowOptions& options() const { return smoother_->options(); }
  // Asynchronous: solutions the publisher re-propagated from, and the epochs re-propagated.
  int solutions_applied() const { return solutions_applied_; }
  long repropagated_epochs() const { return repropagated_; }

 private:
  struct Solution {
    graph::PropagationState state;
    long seq = 0;  // number of epochs the worker had added when it solved
    bool aligned = false;  // the window had used a fix
  };
  using Item = std::variant<OfsEpoch, CameraFix>;
  void Worker();
  // Worker: adds the item to the smoother and solves when due; returns a warning for a
  // rejected item. Anything it throws is a solver failure.
  std::string Process(const Item& item);
  // The solve when due (final: Finish's), through the hook; appends its report.
  void Solve(bool final);
  void Solved();  // worker: after a solve, publish the state
  // Publisher: throws SolverError if the smoother failed.
  void ThrowIfFailed();
  // Synchronous: runs f; what it throws (but an InputError when pass_input) becomes the
  // failure, thrown as SolverError.
  template <typename F>
  void RunSync(F&& f, bool pass_input);

  bool async_;
  const SolveHook before_solve_;
  std::unique_ptr<graph::SlidingWindowSmoother> smoother_;
  bool finished_ = false;  // publisher (read by the worker after stop_, under mutex_)

  // Publisher side (asynchronous).
  graph::EpochPropagator propagator_;
  graph::PropagationState state_;
  std::deque<std::pair<long, OfsEpoch>> since_;  // epochs after the applied solution
  long seq_ = 0;                                 // epochs given
  long applied_seq_ = 0;
  bool have_last_t_ = false;
  double last_t_ = 0.0;
  int n_sensors_ = 0;
  int solutions_applied_ = 0;
  bool known_start_ = false;     // initial_pose_GB given
  bool state_aligned_ = false;   // state_ derives from an aligned solution
  bool last_aligned_ = false;
  long repropagated_ = 0;

  // Shared (under mutex_).
  mutable std::mutex mutex_;
  std::vector<graph::SolveReport> solves_;
  std::string failure_;  // the worker's (or the synchronous solve's) failure, empty if none
  std::condition_variable cv_;
  std::deque<Item> queue_;
  bool stop_ = false;
  bool busy_ = false;
  std::condition_variable idle_cv_;
  bool have_solution_ = false;
  Solution solution_;
  std::vector<TrajectoryPoint> final_;
  std::vector<std::string> warnings_;
  std::thread worker_;
  long worker_seq_ = 0;  // worker thread only
};

}  // namespace ofsfuse::pipeline
