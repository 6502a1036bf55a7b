// The parts of `ofsfuse run`'s report_data.json that are more than paths (pipeline/run.cc
// StageReport; scripts/report.py draws them): the provenance block and the consistency bounds.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "graph/smoother_options.h"

namespace ofsfuse::pipeline {

// {"program", "version", "date" (UTC, ISO 8601), "command", "estimators": {"smoother": every
// registry option, "ekf_rts": every EkfOptions field, "thesis_kf": its tuning}, "model": the
// model settings side by side (pipeline/model_settings.h), "model_differences": [...]}.
nlohmann::json ProvenanceJson(const std::string& command,
                              const graph::BatchSmootherOptions& smoother,
                              const baseline::EkfOptions& ekf,
                              const baseline::ThesisKfOptions& kf);

// The chi-square bounds the report draws: 3-DoF NEES and NIS of one epoch or one fix:
// {"dof": 3, "expected": 3, "band_95": [chi2_3(0.025), chi2_3(0.975)], "p99": chi2_3(0.99)}.
// One run's epochs are correlated in time: the band is what one epoch's value should lie in,
// not a test of the fraction inside (that needs seeds, DESIGN.md "Consistency").
nlohmann::json ChiSquareBoundsJson();

// The program version the sidecars carry (io/files.h SidecarJsonText).
std::string ProgramVersion();
// Now, UTC, "YYYY-MM-DDTHH:MM:SSZ".
std::string UtcNow();

}  // namespace ofsfuse::pipeline
