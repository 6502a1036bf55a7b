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

}  // namespace
}  // namespace ofsfuse::graph
