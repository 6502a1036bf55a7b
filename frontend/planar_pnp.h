// Planar 3-DoF body pose from body-tag corners (DESIGN.md "Camera model", "better than the
// seed"): the robot moves on the table plane, so with T_CG fixed (from the ground tags) and the
// tag heights known (markers.yaml z), a body corner p_B = (px, py, z) is at
//   X_G(x, y, yaw) = (R(yaw) (px, py) + (x, y), z),   u = project(R_CG X_G + t_CG)
// and (x, y, yaw) minimise sum |u_k - u_k^detected|^2 over all corners of all visible body tags:
// 3 unknowns instead of PnP's 6, with no tilt/translation ambiguity to absorb the noise.
//
// Initialisation in closed form: each detected corner is back-projected (cv::undistortPoints),
// its ray intersected with the plane z = z_corner in G, and a 2-D rigid (Kabsch) fit maps the
// corners' (px, py) in B onto those points (exact for noise-free corners). Gauss-Newton follows,
// with the Jacobian d u / d(x, y, yaw) = (d u / d X_C) R_CG (d X_G / d(x, y, yaw)), d u / d X_C
// being projectPoints' d u / d tvec. Outliers: after convergence the tag with the largest
// corner error beyond outlier_threshold_px is dropped and the fit repeated, while >= 1 tag
// remains.
//
// Covariance: sigma^2 (J^T J)^-1 with T_CG exact; with the ground's Cov(rvec_CG, tvec_CG) it
// adds A G Cov_g G^T A^T, A = (J^T J)^-1 J^T, G = d u / d(rvec_CG, tvec_CG) (first-order effect
// of a T_CG error on the minimiser, implicit function theorem).
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "core/se2.h"
#include "core/types.h"
#include "frontend/apriltag_detector.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"
#include "frontend/tag_pose.h"

namespace ofsfuse::frontend {

struct PlanarPnpOptions {
  double corner_sigma_px = 0.3;     // px per axis; sets the covariance (as PnpOptions)
  double outlier_threshold_px = 3.0;  // a tag with a corner farther than this is dropped
  int max_iterations = 20;
};

struct PlanarPnpResult {
  SE2d T_GB;
  Cov3 cov = Cov3::Zero();   // additive (x, y, yaw) errors in G
  // Its parts: the corner noise alone (T_CG exact), and d(x, y, yaw) / d(rvec_CG, tvec_CG), the
  // first-order effect of a T_CG error (A G above; cov = own_cov + G_fix Cov_g G_fix^T with
  // include_ground_cov). Fixes of one frame that share a T_CG have the cross-covariance
  // G_a Cov_g G_b^T (several robots, pipeline/detect.h).
  Cov3 own_cov = Cov3::Zero();
  Eigen::Matrix<double, 3, 6> ground_jacobian = Eigen::Matrix<double, 3, 6>::Zero();
  std::vector<int> tag_ids;  // body tags used (outliers removed)
  int num_corners = 0;       // corners used
  double rms_px = 0.0;       // reprojection RMS over them
  int iterations = 0;
};

// Planar fit of the body tags in `detections` (libapriltag pixel convention; ids not in the map
// or of ground tags ignored) given T_CG (x_C = R(rvec) x_G + tvec; its cov used when
// include_ground_cov). nullopt when no body tag is visible or the fit fails.
std::optional<PlanarPnpResult> SolvePlanarPnp(const std::vector<TagDetection>& detections,
                                              const MarkerMap& markers,
                                              const CameraIntrinsics& camera,
                                              const ObjectPose& T_CG,
                                              const PlanarPnpOptions& options = PlanarPnpOptions(),
                                              bool include_ground_cov = false);

}  // namespace ofsfuse::frontend
