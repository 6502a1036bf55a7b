// The estimators' options, the smoother's summary and the metrics as JSON, written once for the sidecars of
// `ofsfuse smooth|ekf|kf|evaluate --json` and for `ofsfuse run`'s stage keys and metrics.json
// (a stage is re-run when its options' JSON changes, so every field that changes a result
// must be here).
#pragma once
#include <nlohmann/json.hpp>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "eval/metrics.h"
#include "graph/batch_smoother.h"

namespace ofsfuse::pipeline {

// A finite number, or null (JSON has no NaN/inf).
nlohmann::json JsonNumber(double v);

nlohmann::json SmootherOptionsJson(const graph::BatchSmootherOptions& o);
// What a smoother run did: counts of readings and fixes used/rejected, outliers, per-factor chi2,
// solver statistics.
nlohmann::json SmootherSummaryJson(const graph::BatchSmootherResult& r);
nlohmann::json EkfOptionsJson(const baseline::EkfOptions& o);
// The integration mode and the tuning (Q, R) in one object.
nlohmann::json KfOptionsJson(const baseline::ThesisKfOptions& o);
// The keys of `ofsfuse evaluate --json` (lengths in m, angles in deg as named).
nlohmann::json MetricsJson(const eval::Metrics& m);

}  // namespace ofsfuse::pipeline
