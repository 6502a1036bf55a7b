// Camera pose fixes from AprilTags in one frame (DESIGN.md "Camera model", seed eq. 5.14):
// ground tags give T_CG, body tags give T_CB, each from ONE solvePnP over all the corners of all
// the visible tags of that frame (SOLVEPNP_IPPE for coplanar corners, else SOLVEPNP_SQPNP;
// with >= ransac_min_corners an exhaustive RANSAC whose hypotheses are the all-corner pose and
// each tag's own IPPE pose, inliers by corner; Levenberg-Marquardt refinement over the inliers)
//   T_GB = T_CG^-1 * T_CB
// projected onto the table plane: x, y = translation, yaw = atan2(R_GB(1,0), R_GB(0,0)); the
// tilt of z_B from z_G and the height of B's origin are the residuals of that projection.
// Covariances: corner noise sigma (px, per axis, independent) through the PnP Jacobian,
// Cov(rvec, tvec) = sigma^2 (J^T J)^-1 with J = d(pixels)/d(rvec, tvec) at the solution, then
// through the numeric Jacobian of (x, y, yaw) with respect to both PnP solutions.
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/se2.h"
#include "core/types.h"
#include "frontend/apriltag_detector.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"

namespace ofsfuse::frontend {

// libapriltag's corners have their origin at the top-left corner of the first pixel (pixel i
// spans [i, i + 1); pinned down in apriltag_detector_test); OpenCV's camera model puts pixel
// centres at integers.
inline cv::Point2d AprilTagToOpenCvPixel(const cv::Point2d& p) { return p - cv::Point2d(0.5, 0.5); }
inline cv::Point2d OpenCvToAprilTagPixel(const cv::Point2d& p) { return p + cv::Point2d(0.5, 0.5); }

struct PnpOptions {
  // Standard deviation of a detected corner, px per axis. Sets every covariance; libapriltag's
  // corners on sharp, well-lit tags are good to ~0.1-0.3 px.
  double corner_sigma_px = 0.3;
  // RANSAC runs when at least this many corners (2 tags) are visible; with one tag there is no
  // redundancy to vote with. Its hypotheses: all corners together and each tag alone.
  int ransac_min_corners = 8;
  // A corner farther than this from its reprojection is an outlier, px.
  double ransac_threshold_px = 3.0;
};

// Pose of an object frame X (G for ground tags, B for body tags) in the camera frame C (OpenCV:
// x right, y down, z along the optical axis): x_C = R(rvec) x_X + tvec.
struct ObjectPose {
  cv::Vec3d rvec, tvec;
  Eigen::Matrix<double, 6, 6> cov = Eigen::Matrix<double, 6, 6>::Zero();  // of (rvec, tvec)
  std::vector<int> tag_ids;  // the map's tags of this frame that were seen
  int num_corners = 0;       // 4 per tag
  int num_inliers = 0;       // corners kept by RANSAC (all when it did not run)
  double rms_px = 0.0;       // reprojection RMS over the inliers, px
};

// PnP over all the corners of the detected tags of `frame` that are in the map (other ids, and
// tags of the other frame, are ignored). nullopt when none is visible or PnP fails.
std::optional<ObjectPose> SolveTagPnp(const std::vector<TagDetection>& detections,
                                      const MarkerMap& markers, MarkerFrame frame,
                                      const CameraIntrinsics& camera, const PnpOptions& options);

struct PlanarFix {
  SE2d T_GB;
  Cov3 cov = Cov3::Zero();  // additive (x, y, yaw) errors in G
  double tilt_rad = 0.0;    // angle between z_B and z_G (0 for a robot flat on the table)
  double z_m = 0.0;         // height of B's origin above the table plane (0 ideally)
};

// T_GB = T_CG^-1 T_CB projected onto the plane. include_ground_cov = false treats T_CG as exact
// (a T_CG measured once and fixed, whose error is then common to all fixes).
PlanarFix ComposePlanarFix(const ObjectPose& T_CG, const ObjectPose& T_CB,
                           bool include_ground_cov = true);

}  // namespace ofsfuse::frontend
