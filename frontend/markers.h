// Fiducial marker map, markers.yaml (DESIGN.md "Files"):
//
//   family: tag36h11
//   tags:
//     - id: 0
//       size: 0.08            # m, outer edge of the black square (between libapriltag's corners)
//       frame: body           # body | ground
//       pose: [x, y, z, yaw]  # tag centre in B (body) or G (ground); m, rad
//
// Several robots under one camera (docs/file_formats.md "Several robots"): each robot's body
// tags under its name, ground tags in `tags`:
//
//   tags:                     # ground tags only when `robots` is present
//     - {id: 0, size: 0.08, frame: ground, pose: [x, y, z, yaw]}
//   robots:
//     r0:
//       tags:
//         - {id: 10, size: 0.05, frame: body, pose: [x, y, z, yaw]}
//
// Robot names as io::IsValidRobotName; ids unique over the whole file.
// Tags lie flat, facing up (+z). Tag frame: the canonical image (apriltag_to_image) seen from
// above, its column direction along +x_tag and its rows along -y_tag; yaw rotates the tag frame
// about +z of the parent frame.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace ofsfuse::frontend {

enum class MarkerFrame { kBody, kGround };

struct Marker {
  int id = 0;
  double size_m = 0.0;
  MarkerFrame frame = MarkerFrame::kBody;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // tag centre in the parent frame, m
  double yaw_rad = 0.0;
  std::string robot = std::string();  // body tags of a multi-robot map: the robot's name; empty otherwise
};

struct MarkerMap {
  std::string family = "tag36h11";
  std::vector<Marker> tags;  // ids unique
  std::vector<std::string> robots;  // multi-robot map: the robots in file order; empty: one robot
  // nullptr when the id is not in the map.
  const Marker* Find(int id) const;
};

// The 4 corners of the tag in its parent frame (B or G), in libapriltag's corner order
// (TagDetection::corners): tag-frame (-s/2, -s/2), (s/2, -s/2), (s/2, s/2), (-s/2, s/2), z = 0,
// i.e. the canonical image's bottom-left, bottom-right, top-right, top-left.
std::array<Eigen::Vector3d, 4> MarkerCorners(const Marker& marker);

// yaml-cpp reader. Throws InputError("NAME:LINE:COLUMN: ...") for YAML syntax errors, unknown
// keys (top level or per tag), missing keys (id, size, frame, pose; family defaults to tag36h11),
// an unknown family, a negative or non-integer id, duplicate ids, a frame other than
// body/ground, size <= 0, a pose that is not 4 finite numbers, or no tags; with `robots`: a bad
// robot name, a robot without tags, a ground tag under a robot, a body tag at the top level.
MarkerMap ParseMarkersYaml(const std::string& text, const std::string& name);
MarkerMap ReadMarkersYaml(const std::string& path);
// Writes the format above (atomically via PATH.tmp); ParseMarkersYaml reads it back exactly.
void WriteMarkersYaml(const std::string& path, const MarkerMap& markers);
std::string FormatMarkersYaml(const MarkerMap& markers);

}  // namespace ofsfuse::frontend
