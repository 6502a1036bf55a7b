// The process-wide stop request: set by the live mode's SIGINT/SIGTERM handler
// (pipeline/online_session.cc), polled by every loop that can run long (the sparse LM's
// iterations, the window's marginalization, the file replay), so a signal ends any command
// within a second. Nothing else sets it: without a signal, results are unchanged.
#pragma once

#include <atomic>

namespace ofsfuse {

inline std::atomic<bool>& StopFlag() {
  static std::atomic<bool> flag{false};
  return flag;
}
inline bool StopRequested() { return StopFlag().load(std::memory_order_relaxed); }
inline void RequestStop() { StopFlag().store(true, std::memory_order_relaxed); }

}  // namespace ofsfuse
