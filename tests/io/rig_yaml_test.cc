// rig.yaml reader/writer: DESIGN.md's example, defaults, every key checked with its line and
// column, exact round trips, and check_run.py reading what the writer writes.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "core/error.h"
#include "io/files.h"
#include "tests/io/io_test_util.h"

namespace ofsfuse::io {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

std::string ErrorOf(const std::string& text) {
  try {
    ParseRigYaml(text, "rig.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

// DESIGN.md's example, verbatim apart from a second sensor.
const char* kDesignRig = R"(sensors:                  # one entry per OFS, in ofs.csv column order
  - name: ofs0
    position: [0.0, 0.259]  # m, in B
    mount_angle: 0.0        # rad
    scale: 0.0005           # m per count
    handedness: right       # right | left
  - name: ofs1
    position: [-0.224, -0.13]
    mount_angle: 2.0944
    scale: 5.1e-4
    handedness: left
noise:
  count_sigma: 0.5          # counts, per axis per reading
camera:
  sigma_xy: 0.0025          # m, used when camera.csv has no covariance
  sigma_yaw: 0.0062         # rad
  # sigma_x, sigma_y: optional, override sigma_xy per axis
)";

TEST(RigYaml, ParsesTheDesignExample) {
  const Rig rig = ParseRigYaml(kDesignRig, "rig.yaml");
  ASSERT_EQ(rig.sensors.size(), 2u);
  EXPECT_EQ(rig.sensors[0].name, "ofs0");
  EXPECT_EQ(rig.sensors[0].p_B, Eigen::Vector2d(0.0, 0.259));
  EXPECT_EQ(rig.sensors[0].scale_m_per_count, 0.0005);
  EXPECT_EQ(rig.sensors[0].handedness, +1);
  EXPECT_EQ(rig.sensors[1].p_B, Eigen::Vector2d(-0.224, -0.13));
  EXPECT_EQ(rig.sensors[1].mount_angle_rad, 2.0944);
  EXPECT_EQ(rig.sensors[1].scale_m_per_count, 5.1e-4);
  EXPECT_EQ(rig.sensors[1].handedness, -1);
  EXPECT_EQ(rig.count_sigma, 0.5);
  EXPECT_EQ(rig.camera_sigma_x, 0.0025);
  EXPECT_EQ(rig.camera_sigma_y, 0.0025);
  EXPECT_EQ(rig.camera_sigma_yaw, 0.0062);
}

TEST(RigYaml, MissingOptionalKeysTakeDefaults) {
  const Rig rig = ParseRigYaml("sensors:\n  - position: [1, 2]\n    scale: 0.001\n", "r");
  const Rig defaults;
  ASSERT_EQ(rig.sensors.size(), 1u);
  EXPECT_EQ(rig.sensors[0].name, "ofs0");
  EXPECT_EQ(rig.sensors[0].mount_angle_rad, 0.0);
  EXPECT_EQ(rig.sensors[0].handedness, 1);
  EXPECT_EQ(rig.count_sigma, defaults.count_sigma);
  EXPECT_EQ(rig.camera_sigma_x, defaults.camera_sigma_x);
  EXPECT_EQ(rig.camera_sigma_yaw, defaults.camera_sigma_yaw);
  // Empty sections are allowed too.
  EXPECT_EQ(ParseRigYaml("sensors:\n  - {position: [1, 2], scale: 0.001}\nnoise:\ncamera:\n", "r")
                .count_sigma,
            defaults.count_sigma);
}

TEST(RigYaml, SigmaXyIsOverriddenPerAxisInAnyKeyOrder) {
  const std::string base = "sensors:\n  - {position: [0, 0], scale: 0.001}\ncamera:\n";
  const Rig a = ParseRigYaml(base + "  sigma_y: 0.004\n  sigma_xy: 0.002\n", "r");
  EXPECT_EQ(a.camera_sigma_x, 0.002);
  EXPECT_EQ(a.camera_sigma_y, 0.004);
  const Rig b = ParseRigYaml(base + "  sigma_x: 0.003\n", "r");
  EXPECT_EQ(b.camera_sigma_x, 0.003);
  EXPECT_EQ(b.camera_sigma_y, Rig().camera_sigma_y);
}

TEST(RigYaml, PlausibilityLimitsAndMaxCountReadWrittenAndChecked) {
  // Defaults (ADNS-3080: 128 counts per row; core/rig.h PlausibilityLimits).
  const Rig d = ParseRigYaml(kDesignRig, "rig.yaml");
  EXPECT_EQ(d.sensors[0].max_count, 128.0);
  EXPECT_EQ(d.limits.max_gap_s, PlausibilityLimits().max_gap_s);
  std::string s = kDesignRig;
  s.replace(s.find("    scale: 5.1e-4"), 17, "    scale: 5.1e-4\n    max_count: 512");
  s += "limits:\n  max_speed_m_s: 2.0\n  max_gap_s: 0.5\n";
  const Rig r = ParseRigYaml(s, "rig.yaml");
  EXPECT_EQ(r.sensors[1].max_count, 512.0);
  EXPECT_EQ(r.limits.max_speed_m_s, 2.0);
  EXPECT_EQ(r.limits.max_gap_s, 0.5);
  // Round trip through the writer (non-default values only are written).
  const std::string path = ::testing::TempDir() + "/rig_limits.yaml";
  WriteRigYaml(path, r);
  const Rig back = ReadRigYaml(path);
  EXPECT_EQ(back.sensors[1].max_count, 512.0);
  EXPECT_EQ(back.sensors[0].max_count, 128.0);
  EXPECT_EQ(back.limits.max_gap_s, 0.5);
  EXPECT_THAT(ErrorOf(std::string(kDesignRig) + "limits:\n  max_gap_s: -1\n"),
              HasSubstr("limits.max_gap_s"));
  s = kDesignRig;
  s.replace(s.find("name: ofs1"), 10, "name: ofs0");
  EXPECT_THAT(ErrorOf(s), HasSubstr("sensors[1].name: expected a name no other sensor has"));
}

TEST(RigYaml, RejectsUnknownKeysWithLineAndColumn) {
  EXPECT_THAT(ErrorOf(std::string(kDesignRig) + "extra: 1\n"),
              HasSubstr("rig.yaml:18:1: unknown key; expected one of sensors, noise, camera, "
                        "limits, got 'extra'"));
  std::string s = kDesignRig;
  s.replace(s.find("    scale: 5.1e-4"), 17, "    scal: 5.1e-4");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:10:5: sensors[1]: unknown key; expected one of "
                                    "name, position, mount_angle, scale, handedness, max_count, got 'scal'"));
  s = kDesignRig;
  s.replace(s.find("  count_sigma"), 13, "  count_sigm");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:13:3: noise: unknown key; expected one of "
                                    "count_sigma, got 'count_sigm'"));
  s = kDesignRig;
  s.replace(s.find("  sigma_yaw"), 11, "  sigma_ya ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:16:3: camera: unknown key"));
  EXPECT_THAT(ErrorOf(s), HasSubstr("got 'sigma_ya'"));
}

TEST(RigYaml, RejectsBadValues) {
  std::string s = kDesignRig;
  s.replace(s.find("scale: 5.1e-4"), 13, "scale: -5e-4 ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:10:12: sensors[1].scale: expected a positive "
                                    "number (m per count), got '-5e-4'"));
  s = kDesignRig;
  s.replace(s.find("scale: 5.1e-4"), 13, "scale: 0     ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:10:12: sensors[1].scale: expected a positive"));
  s = kDesignRig;
  s.replace(s.find("scale: 5.1e-4"), 13, "scale: .nan  ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:10:12: sensors[1].scale: expected a finite number, "
                                    "got '.nan'"));
  s = kDesignRig;
  s.replace(s.find("handedness: left"), 16, "handedness: up  ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:11:17: sensors[1].handedness: expected right or "
                                    "left, got 'up'"));
  s = kDesignRig;
  s.replace(s.find("[-0.224, -0.13]"), 15, "[-0.224]       ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:8:15: sensors[1].position: expected [x, y] in "
                                    "metres, got 'a sequence'"));
  s = kDesignRig;
  s.replace(s.find("[-0.224, -0.13]"), 15, "[-0.224, abc]  ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:8:24: sensors[1].position[1]: expected a finite "
                                    "number, got 'abc'"));
  s = kDesignRig;
  s.replace(s.find("count_sigma: 0.5"), 16, "count_sigma: -1 ");
  EXPECT_THAT(ErrorOf(s), HasSubstr("rig.yaml:13:16: noise.count_sigma: expected a positive"));
}

// Well formed but absurd (issue 17): a scale of 1e200 m per count crashed calibrate-ofs
// (SIGSEGV) and gave smooth and ekf exit 0; a sensor 1e200 m off, sigmas of 1e300 or 1e-300.
TEST(RigYaml, RejectsPhysicallyAbsurdValuesAtTheirLine) {
  auto with = [](const std::string& from, const std::string& to) {
    std::string s = kDesignRig;
    s.replace(s.find(from), from.size(), to);
    return s;
  };
  EXPECT_THAT(ErrorOf(with("scale: 5.1e-4", "scale: 1e200")),
              HasSubstr("rig.yaml:10:12: sensors[1].scale: expected 1e-09 .. 0.1 m per count "
                        "(an optical-flow sensor's scale), got '1e200'"));
  EXPECT_THAT(ErrorOf(with("scale: 5.1e-4", "scale: 1e-12")),
              HasSubstr("rig.yaml:10:12: sensors[1].scale: expected 1e-09 .. 0.1"));
  EXPECT_THAT(ErrorOf(with("[-0.224, -0.13]", "[-0.224, -1e200]")),
              HasSubstr("rig.yaml:8:24: sensors[1].position[1]: expected a position on the "
                        "robot, |x|, |y| <= 10 m, got '-1e200'"));
  EXPECT_THAT(ErrorOf(with("count_sigma: 0.5", "count_sigma: 1e300")),
              HasSubstr("rig.yaml:13:16: noise.count_sigma: expected 1e-06 .. 1e+06 counts"));
  EXPECT_THAT(ErrorOf(with("sigma_xy: 0.0025", "sigma_xy: 1e-300")),
              HasSubstr("rig.yaml:15:13: camera.sigma_xy: expected 1e-09 .. 1000 m"));
  EXPECT_THAT(ErrorOf(with("sigma_yaw: 0.0062", "sigma_yaw: 1e300")),
              HasSubstr("rig.yaml:16:14: camera.sigma_yaw: expected 1e-09 .. 100 rad"));
  // The edges are rigs (a bare chip at 1e-9 m per count would be absurd too, but is allowed).
  EXPECT_NO_THROW(ParseRigYaml(with("scale: 5.1e-4", "scale: 0.1"), "r"));
  EXPECT_NO_THROW(ParseRigYaml(with("[-0.224, -0.13]", "[-10, 10]"), "r"));
  // The writer refuses what the reader would.
  Rig rig = ParseRigYaml(kDesignRig, "r");
  rig.sensors[0].scale_m_per_count = 1e200;
  EXPECT_THROW(RigYamlText("r", rig), std::invalid_argument);
}

TEST(RigYaml, RejectsMissingAndMalformedStructure) {
  EXPECT_THAT(ErrorOf(""), HasSubstr("rig.yaml:1:1: expected a map"));
  EXPECT_THAT(ErrorOf("noise:\n  count_sigma: 1\n"),
              HasSubstr("rig.yaml:1:1: missing key 'sensors'"));
  EXPECT_THAT(ErrorOf("sensors: []\n"), HasSubstr("rig.yaml:1:10: sensors: expected a sequence"));
  EXPECT_THAT(ErrorOf("sensors:\n  - position: [0, 0]\n"),
              HasSubstr("rig.yaml:2:5: sensors[0]: missing key 'scale'"));
  EXPECT_THAT(ErrorOf("sensors:\n  - scale: 0.001\n    scale: 0.002\n    position: [0, 0]\n"),
              HasSubstr("rig.yaml:3:5: sensors[0]: expected each key once, repeated key, got "
                        "'scale'"));
  EXPECT_THAT(ErrorOf("sensors:\n  - 3\n"), HasSubstr("rig.yaml:2:5: sensors[0]: expected a map"));
}

TEST(RigYaml, RejectsBadYamlSyntaxWithItsLine) {
  const std::string msg = ErrorOf("sensors:\n  - position: [0, 0\n    scale: 1\n");
  EXPECT_THAT(msg, HasSubstr("rig.yaml:"));
  EXPECT_THAT(msg, HasSubstr("expected valid YAML"));
  // yaml-cpp reports the unclosed flow sequence where it gives up; the line is in the file.
  const std::string msg2 = ErrorOf("sensors:\n  - name: a\n   bad: [\n");
  EXPECT_THAT(msg2, ::testing::MatchesRegex("rig\\.yaml:[23]:[0-9]+: expected valid YAML.*"));
}

Rig RandomRig(std::mt19937* rng, int n) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Rig rig;
  for (int i = 0; i < n; ++i) {
    OfsSensor s;
    s.name = i == 1 ? "front \"left\": yes" : "ofs" + std::to_string(i);
    s.p_B = Eigen::Vector2d(0.3 * u(*rng), 0.3 * u(*rng));
    s.mount_angle_rad = 3 * u(*rng);
    s.scale_m_per_count = 1e-5 * (2 + u(*rng));  // written as 1.xe-05: PyYAML needs the '.'
    s.handedness = i % 2 ? -1 : 1;
    rig.sensors.push_back(s);
  }
  rig.count_sigma = 0.5 + 0.1 * u(*rng);
  rig.camera_sigma_x = 1e-3 * (2 + u(*rng));
  rig.camera_sigma_y = n % 2 ? rig.camera_sigma_x : 1e-3 * (2 + u(*rng));
  rig.camera_sigma_yaw = 1e-2 * (1 + u(*rng));
  return rig;
}

TEST(RigYaml, WriteReadRoundTripIsExact) {
  const fs::path dir = TempDir();
  const std::string path = (dir / "rig.yaml").string();
  for (int n = 1; n <= 4; ++n) {
    std::mt19937 rng(n);
    const Rig rig = RandomRig(&rng, n);
    WriteRigYaml(path, rig);
    const Rig back = ReadRigYaml(path);
    ASSERT_EQ(back.sensors.size(), rig.sensors.size());
    for (int i = 0; i < n; ++i) {
      EXPECT_EQ(back.sensors[i].name, rig.sensors[i].name);
      EXPECT_EQ(back.sensors[i].p_B, rig.sensors[i].p_B);
      EXPECT_EQ(back.sensors[i].mount_angle_rad, rig.sensors[i].mount_angle_rad);
      EXPECT_EQ(back.sensors[i].scale_m_per_count, rig.sensors[i].scale_m_per_count);
      EXPECT_EQ(back.sensors[i].handedness, rig.sensors[i].handedness);
    }
    EXPECT_EQ(back.count_sigma, rig.count_sigma);
    EXPECT_EQ(back.camera_sigma_x, rig.camera_sigma_x);
    EXPECT_EQ(back.camera_sigma_y, rig.camera_sigma_y);
    EXPECT_EQ(back.camera_sigma_yaw, rig.camera_sigma_yaw);
  }
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(RigYaml, WriterRejectsNonPositiveScale) {
  const fs::path dir = TempDir();
  Rig rig;
  rig.sensors.resize(1);
  rig.sensors[0].scale_m_per_count = 0.0;
  EXPECT_THROW(WriteRigYaml((dir / "rig.yaml").string(), rig), std::invalid_argument);
  EXPECT_FALSE(fs::exists(dir / "rig.yaml"));
  fs::remove_all(dir);
}

TEST(RigYaml, CheckRunAcceptsWhatTheWriterWrites) {
  if (!CheckRunAvailable()) GTEST_SKIP() << "no /usr/bin/python3 or " << CheckRunScript();
  const fs::path dir = TempDir();
  for (int n : {1, 3}) {
    std::mt19937 rng(100 + n);
    const fs::path path = dir / "rig.yaml";
    WriteRigYaml(path.string(), RandomRig(&rng, n));
    EXPECT_EQ(CheckRun("rig", path), 0) << "see " << path << ".check";
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::io
