#include "graph/smoother_config.h"

#include <gtest/gtest.h>

#include "core/error.h"

namespace ofsfuse::graph {
namespace {

TEST(SmootherConfig, MapsKeysToOptions) {
  BatchSmootherOptions o;
  ApplySmootherYaml(
      "bias_model: additive+scale\n"
      "bias_dt_s: 2.5\n"
      "camera_loss: cauchy\n"
      "camera_loss_scale: 2\n"
      "squal_min: 20\n"
      "squal_action: drop\n"
      "covariance: true\n"
      "initial_pose: [0.1, -0.2, 3.0]\n",
      "smoother.yaml", &o);
  EXPECT_EQ(o.bias_model, BiasModel::kAdditiveScale);
  EXPECT_DOUBLE_EQ(o.bias_dt_s, 2.5);
  EXPECT_EQ(o.camera_loss, LossType::kCauchy);
  EXPECT_DOUBLE_EQ(o.camera_loss_scale, 2.0);
  EXPECT_EQ(o.squal_min, 20);
  EXPECT_EQ(o.squal_action, SqualAction::kDrop);
  EXPECT_TRUE(o.covariance);
  ASSERT_TRUE(o.initial_pose_GB.has_value());
  EXPECT_DOUBLE_EQ((*o.initial_pose_GB)(2), 3.0);
  EXPECT_DOUBLE_EQ(o.motion_sigma_xy, BatchSmootherOptions{}.motion_sigma_xy);  // untouched
}

TEST(SmootherConfig, EmptyTextKeepsDefaults) {
  BatchSmootherOptions o;
  ApplySmootherYaml("", "s.yaml", &o);
  EXPECT_EQ(o.bias_model, BatchSmootherOptions{}.bias_model);
}

std::string ErrorOf(const std::string& text) {
  BatchSmootherOptions o;
  try {
    ApplySmootherYaml(text, "s.yaml", &o);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(SmootherConfig, UnknownKeyIsAnErrorWithItsLine) {
  const std::string e = ErrorOf("bias_dt_s: 1\nbias_dtt: 2\n");
  EXPECT_NE(e.find("s.yaml:2:1:"), std::string::npos) << e;
  EXPECT_NE(e.find("bias_dtt"), std::string::npos) << e;
}

TEST(SmootherConfig, BadValuesAreErrorsWithTheirPosition) {
  EXPECT_NE(ErrorOf("bias_dt_s: fast\n").find("s.yaml:1:12:"), std::string::npos);
  EXPECT_NE(ErrorOf("\nbias_model: quadratic\n").find("s.yaml:2:13:"), std::string::npos);
  EXPECT_NE(ErrorOf("initial_pose: [1, 2]\n").find("expected [x, y, yaw]"), std::string::npos);
  EXPECT_NE(ErrorOf("covariance: maybe\n").find("true or false"), std::string::npos);
  EXPECT_NE(ErrorOf("a: [1\n").find("s.yaml:"), std::string::npos);
  EXPECT_NE(ErrorOf("- 1\n- 2\n").find("expected a mapping"), std::string::npos);
}

// The registry drives the YAML reader, --set and the text form: a YAML file that sets every
// field to a value other than its default, read back, must change every field; --set of each
// field's text must reproduce it exactly.
TEST(SmootherOptionsRegistry, EveryFieldRoundTripsThroughYamlAndSet) {
  const BatchSmootherOptions defaults;
  std::string yaml;
  BatchSmootherOptions want;
  for (const OptionField& f : SmootherOptionFields()) {
    switch (f.type) {
      case OptionField::Type::kDouble: want.*f.d = defaults.*f.d + 0.25; break;
      case OptionField::Type::kInt: want.*f.i = defaults.*f.i + 3; break;
      case OptionField::Type::kBool: want.*f.b = !(defaults.*f.b); break;
      case OptionField::Type::kChoice:
        ASSERT_GE(f.choices.size(), 2u) << f.name;
        f.set_text(&want, f.choices.back() == f.get_text(defaults) ? f.choices.front()
                                                                   : f.choices.back());
        break;
      case OptionField::Type::kPose: want.initial_pose_GB = Eigen::Vector3d(0.5, -0.25, 1.5); break;
    }
    const std::string text = OptionText(f, want);
    ASSERT_NE(text, OptionText(f, defaults)) << f.name;
    yaml += f.name + ": " + (f.type == OptionField::Type::kPose ? "[" + text + "]" : text) + "\n";
  }
  BatchSmootherOptions from_yaml, from_set;
  ApplySmootherYaml(yaml, "all.yaml", &from_yaml);
  for (const OptionField& f : SmootherOptionFields()) {
    EXPECT_EQ(OptionText(f, from_yaml), OptionText(f, want)) << f.name;
    SetOptionFromText(f.name, OptionText(f, want), "--set", &from_set);
    EXPECT_EQ(OptionText(f, from_set), OptionText(f, want)) << f.name;
  }
  EXPECT_GE(SmootherOptionFields().size(), 31u);
  EXPECT_NE(SmootherOptionsTable().find("camera_gate_sigma 5 sigma:"), std::string::npos);
}

// Validation walks the registry: every field declared positive rejects 0 and names itself.
TEST(SmootherOptionsRegistry, ValidationNamesTheField) {
  int checked = 0;
  for (const OptionField& f : SmootherOptionFields()) {
    if (f.check != OptionField::Check::kPositive) continue;
    BatchSmootherOptions o;
    if (f.type == OptionField::Type::kDouble) o.*f.d = 0.0;
    if (f.type == OptionField::Type::kInt) o.*f.i = 0;
    try {
      ValidateOptions(o, "smoother");
      ADD_FAILURE() << f.name << " = 0 accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(f.name + " must be positive"), std::string::npos)
          << e.what();
    }
    ++checked;
  }
  EXPECT_GE(checked, 12);
  BatchSmootherOptions o;
  EXPECT_THROW(ApplySmootherSettings({"camera_gate_sigma"}, "--set", &o), InputError);
  EXPECT_THROW(ApplySmootherSettings({"no_such_key=1"}, "--set", &o), InputError);
  EXPECT_THROW(ApplySmootherSettings({"max_iterations=2.5"}, "--set", &o), InputError);
  EXPECT_THROW(ApplySmootherSettings({"initial_pose=1,2"}, "--set", &o), InputError);
  ApplySmootherSettings({"max_iterations=7", "solver=ceres", "initial_pose=1,2,0.5"}, "--set", &o);
  EXPECT_EQ(o.max_iterations, 7);
  EXPECT_EQ(o.solver, SolverType::kCeres);
  ASSERT_TRUE(o.initial_pose_GB.has_value());
  EXPECT_EQ((*o.initial_pose_GB)(2), 0.5);
}

}  // namespace
}  // namespace ofsfuse::graph
