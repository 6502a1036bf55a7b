#include "pipeline/report_data.h"

#include <ctime>

#include "eval/metrics.h"
#include "io/files.h"
#include "pipeline/model_settings.h"
#include "pipeline/options_json.h"

namespace ofsfuse::pipeline {

using nlohmann::json;

std::string ProgramVersion() {
  // The version is compiled into io/ only: read it from the sidecar text io writes.
  return json::parse(io::SidecarJsonText(json::object(), json::object())).value("version", "");
}

std::string UtcNow() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

json ProvenanceJson(const std::string& command, const graph::BatchSmootherOptions& smoother,
                    const baseline::EkfOptions& ekf, const baseline::ThesisKfOptions& kf) {
  const std::vector<ModelSetting> model = CompareModels(smoother, ekf, kf);
  // Every registry option, an unset one (initial_pose_GB) as null.
  json smoother_json = SmootherOptionsJson(smoother);
  for (const graph::OptionField& f : graph::SmootherOptionFields()) {
    if (!smoother_json.contains(f.name)) smoother_json[f.name] = nullptr;
  }
  return {{"program", "ofsfuse"},
          {"version", ProgramVersion()},
          {"date", UtcNow()},
          {"command", command},
          {"estimators",
           {{"smoother", smoother_json},
            {"ekf_rts", EkfOptionsJson(ekf)},
            {"thesis_kf", KfOptionsJson(kf)}}},
          {"model", ModelSettingsJson(model)},
          {"model_differences", ModelDifferences(model)}};
}

json ChiSquareBoundsJson() {
  return {{"dof", 3},
          {"expected", 3.0},
          {"band_95", {eval::ChiSquareQuantile(0.025, 3), eval::ChiSquareQuantile(0.975, 3)}},
          {"p99", eval::ChiSquareQuantile(0.99, 3)}};
}

}  // namespace ofsfuse::pipeline
