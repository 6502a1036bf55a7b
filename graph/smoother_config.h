// smoother.yaml: a flat mapping whose keys are the field names of BatchSmootherOptions
// (batch_smoother.h documents each one), e.g.
//   bias_model: additive+scale   # none | additive | scale | additive+scale
//   bias_dt_s: 2.0
//   camera_loss: cauchy          # none | huber | cauchy
//   initial_pose: [0.1, 0.2, 0.0]   # x m, y m, yaw rad
// Keys not given keep their current value. Takes the text, not the file (graph/ reads no files).
#pragma once

#include <string>
#include <vector>

#include "graph/batch_smoother.h"

namespace ofsfuse::graph {

// Throws InputError("NAME:LINE:COLUMN: ...") on a YAML syntax error, an unknown key, or a value
// of the wrong type or range.
void ApplySmootherYaml(const std::string& text, const std::string& name,
                       BatchSmootherOptions* options);

// KEY=VALUE settings (the CLI's --set), applied in order; InputError naming `where`, the key and
// the value for a malformed entry, an unknown key or a value that does not parse.
void ApplySmootherSettings(const std::vector<std::string>& key_values, const std::string& where,
                           BatchSmootherOptions* options);

// Every option of the registry, one line each: name, default, unit, meaning (--list-options).
std::string SmootherOptionsTable();

}  // namespace ofsfuse::graph
