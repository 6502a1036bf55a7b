#include "frontend/tag_pose.h"

#include <cmath>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>

namespace ofsfuse::frontend {
namespace {

struct Pose3 {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
};

Pose3 FromRvecTvec(const cv::Vec3d& rvec, const cv::Vec3d& tvec) {
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Pose3 p;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) p.R(i, j) = R(i, j);
    p.t(i) = tvec[i];
  }
  return p;
}

// (x, y, yaw, tilt, z) of T_GB = T_CG^-1 T_CB.
Eigen::Matrix<double, 5, 1> Planar(const cv::Vec3d& rg, const cv::Vec3d& tg, const cv::Vec3d& rb,
                                   const cv::Vec3d& tb) {
  const Pose3 cg = FromRvecTvec(rg, tg), cb = FromRvecTvec(rb, tb);
  const Eigen::Matrix3d R_GB = cg.R.transpose() * cb.R;
  const Eigen::Vector3d t_GB = cg.R.transpose() * (cb.t - cg.t);
  Eigen::Matrix<double, 5, 1> out;
  out << t_GB.x(), t_GB.y(), std::atan2(R_GB(1, 0), R_GB(0, 0)),
      std::acos(std::clamp(R_GB(2, 2), -1.0, 1.0)), t_GB.z();
  return out;
}

}  // namespace

std::optional<ObjectPose> SolveTagPnp(const std::vector<TagDetection>& detections,
                                      const MarkerMap& markers, MarkerFrame frame,
                                      const CameraIntrinsics& camera, const PnpOptions& options) {
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  ObjectPose pose;
  for (const TagDetection& d : detections) {
    const Marker* m = markers.Find(d.id);
    if (!m || m->frame != frame) continue;
    const std::array<Eigen::Vector3d, 4> corners = MarkerCorners(*m);
    for (int k = 0; k < 4; ++k) {
      object.emplace_back(corners[k].x(), corners[k].y(), corners[k].z());
      image.push_back(AprilTagToOpenCvPixel(d.corners[k]));
    }
    pose.tag_ids.push_back(d.id);
  }
  if (object.size() < 4) return std::nullopt;
  pose.num_corners = static_cast<int>(object.size());
  bool coplanar = true;
  for (const cv::Point3d& p : object) coplanar = coplanar && std::abs(p.z - object[0].z) < 1e-9;
  // IPPE is exact for a plane (any plane: it fits one), SQPNP is the general globally optimal one.
  const int flags = coplanar ? cv::SOLVEPNP_IPPE : cv::SOLVEPNP_SQPNP;
  const cv::Mat K(camera.K);
  // Hypotheses: the pose from all corners, and, when RANSAC applies, the pose from each tag on
  // its own (a tag is the natural minimal sample: a misdetection spoils its 4 corners together,
  // and IPPE gives a full pose from one square). The hypothesis with the most corners within
  // ransac_threshold_px (then the smallest squared error over them) wins; exhaustive, since a
  // frame holds few tags.
  struct Hypothesis {
    cv::Mat rvec, tvec;
  };
  std::vector<Hypothesis> hypotheses;
  auto solve = [&](const std::vector<cv::Point3d>& obj, const std::vector<cv::Point2d>& img,
                   int flag) {
    Hypothesis h;
    try {
      if (cv::solvePnP(obj, img, K, camera.dist, h.rvec, h.tvec, false, flag))
        hypotheses.push_back(h);
    } catch (const cv::Exception&) {
    }
  };
  solve(object, image, flags);
  // IPPE's closed form over many coplanar corners is not the ML pose: on a wide plane seen
  // nearly face-on it can miss far corners by more than ransac_threshold_px (4-5 px in 12 of
  // 20000 draws of TagPose.PropagatedCovarianceMatchesMonteCarlo's setup), and gating before
  // refinement then keeps a subset (4-14 of 16 inliers). SQPNP, globally optimal, is a second
  // all-corner hypothesis: 0 of 20000.
  if (coplanar) solve(object, image, cv::SOLVEPNP_SQPNP);
  const bool ransac = pose.num_corners >= options.ransac_min_corners;
  if (ransac) {
    for (int t = 0; t + 4 <= pose.num_corners; t += 4) {
      const std::vector<cv::Point3d> obj(object.begin() + t, object.begin() + t + 4);
      const std::vector<cv::Point2d> img(image.begin() + t, image.begin() + t + 4);
      solve(obj, img, cv::SOLVEPNP_IPPE);
    }
  }
  if (hypotheses.empty()) return std::nullopt;
  const double thr2 = options.ransac_threshold_px * options.ransac_threshold_px;
  const cv::TermCriteria lm_criteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-12);
  // Corners within the threshold of pose (r, t) and their squared error sum.
  auto score = [&](const cv::Mat& r, const cv::Mat& t, std::vector<int>* in) {
    std::vector<cv::Point2d> proj;
    cv::projectPoints(object, r, t, K, camera.dist, proj);
    in->clear();
    double sq = 0.0;
    for (int i = 0; i < pose.num_corners; ++i) {
      const cv::Point2d e = proj[i] - image[i];
      if (!ransac || e.dot(e) <= thr2) {
        in->push_back(i);
        sq += e.dot(e);
      }
    }
    return sq;
  };
  auto refine = [&](const std::vector<int>& in, cv::Mat& r, cv::Mat& t) {
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    for (int i : in) {
      obj.push_back(object[i]);
      img.push_back(image[i]);
    }
    cv::solvePnPRefineLM(obj, img, K, camera.dist, r, t, lm_criteria);
  };
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  double best_sq = 0.0;
  for (Hypothesis& h : hypotheses) {
    // Local optimisation: a closed-form pose (IPPE is not the ML estimate, and one tag's pose
    // extrapolates poorly to far tags) is refined on its inliers twice before it is scored.
    std::vector<int> in;
    double sq = score(h.rvec, h.tvec, &in);
    for (int round = 0; round < 2 && in.size() >= 4; ++round) {
      refine(in, h.rvec, h.tvec);
      sq = score(h.rvec, h.tvec, &in);
    }
    if (in.size() > inliers.size() || (in.size() == inliers.size() && sq < best_sq)) {
      inliers = in;
      best_sq = sq;
      rvec = h.rvec.clone();
      tvec = h.tvec.clone();
    }
  }
  if (inliers.size() < 4) return std::nullopt;
  std::vector<cv::Point3d> obj_in;
  std::vector<cv::Point2d> img_in;
  for (int i : inliers) {
    obj_in.push_back(object[i]);
    img_in.push_back(image[i]);
  }
  // Minimises the reprojection error over the inliers: the ML estimate under Gaussian corners.
  cv::solvePnPRefineLM(obj_in, img_in, K, camera.dist, rvec, tvec, lm_criteria);
  pose.rvec = cv::Vec3d(rvec.reshape(1, 3));
  pose.tvec = cv::Vec3d(tvec.reshape(1, 3));
  pose.num_inliers = static_cast<int>(obj_in.size());
  std::vector<cv::Point2d> projected;
  cv::Mat jac;
  cv::projectPoints(obj_in, rvec, tvec, K, camera.dist, projected, jac);
  double sq = 0.0;
  for (size_t i = 0; i < projected.size(); ++i) {
    const cv::Point2d e = projected[i] - img_in[i];
    sq += e.dot(e);
  }
  pose.rms_px = std::sqrt(sq / projected.size());
  // Columns 0..5 of projectPoints' Jacobian are d(u, v)/d(rvec, tvec).
  Eigen::MatrixXd J(jac.rows, 6);
  for (int r = 0; r < jac.rows; ++r)
    for (int c = 0; c < 6; ++c) J(r, c) = jac.at<double>(r, c);
  const Eigen::Matrix<double, 6, 6> JtJ = J.transpose() * J;
  pose.cov = options.corner_sigma_px * options.corner_sigma_px *
             JtJ.ldlt().solve(Eigen::Matrix<double, 6, 6>::Identity());
  return pose;
}

PlanarFix ComposePlanarFix(const ObjectPose& T_CG, const ObjectPose& T_CB,
                           bool include_ground_cov) {
  const Eigen::Matrix<double, 5, 1> f0 = Planar(T_CG.rvec, T_CG.tvec, T_CB.rvec, T_CB.tvec);
  PlanarFix fix;
  fix.T_GB = SE2d(f0(0), f0(1), f0(2));
  fix.tilt_rad = f0(3);
  fix.z_m = f0(4);
  // Central differences of (x, y, yaw) in the 12 PnP parameters (ground 0..5, body 6..11).
  Eigen::Matrix<double, 3, 12> F;
  const double h = 1e-6;  // rad and m: truncation ~h^2, rounding ~1e-16/h, both << 1e-9
  for (int j = 0; j < 12; ++j) {
    cv::Vec3d p[4] = {T_CG.rvec, T_CG.tvec, T_CB.rvec, T_CB.tvec};
    cv::Vec3d m[4] = {T_CG.rvec, T_CG.tvec, T_CB.rvec, T_CB.tvec};
    p[j / 3][j % 3] += h;
    m[j / 3][j % 3] -= h;
    const Eigen::Matrix<double, 5, 1> fp = Planar(p[0], p[1], p[2], p[3]);
    const Eigen::Matrix<double, 5, 1> fm = Planar(m[0], m[1], m[2], m[3]);
    Eigen::Vector3d d = (fp - fm).head<3>();
    d(2) = WrapAngle(d(2));
    F.col(j) = d / (2.0 * h);
  }
  const Eigen::Matrix<double, 3, 6> F_g = F.leftCols<6>(), F_b = F.rightCols<6>();
  fix.cov = F_b * T_CB.cov * F_b.transpose();
  if (include_ground_cov) fix.cov += F_g * T_CG.cov * F_g.transpose();
  fix.cov = 0.5 * (fix.cov + fix.cov.transpose());
  return fix;
}

}  // namespace ofsfuse::frontend
