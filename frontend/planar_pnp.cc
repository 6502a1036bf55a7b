#include "frontend/planar_pnp.h"

#include <cmath>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>

namespace ofsfuse::frontend {
namespace {

struct Corner {
  int tag = 0;             // index into the used tags
  Eigen::Vector3d p_B;     // corner in B (z = height above the table)
  cv::Point2d uv;          // detected, OpenCV pixels
};

Eigen::Matrix3d RotationOf(const cv::Vec3d& rvec) {
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d out;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out(i, j) = R(i, j);
  return out;
}

struct Linearisation {
  Eigen::VectorXd r;            // predicted - detected, 2 per corner
  Eigen::MatrixXd J;            // d r / d(x, y, yaw)
  Eigen::Matrix<double, Eigen::Dynamic, 6> G;  // d r / d(rvec_CG, tvec_CG)
};

Linearisation Linearise(const std::vector<Corner>& corners, const SE2d& T_GB,
                        const CameraIntrinsics& camera, const ObjectPose& T_CG,
                        const Eigen::Matrix3d& R_CG) {
  const int n = static_cast<int>(corners.size());
  std::vector<cv::Point3d> X_G(n);
  const Mat2<double> R = T_GB.rotation();
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector2d xy = T_GB * corners[k].p_B.head<2>();
    X_G[k] = cv::Point3d(xy.x(), xy.y(), corners[k].p_B.z());
  }
  std::vector<cv::Point2d> uv;
  cv::Mat jac;
  cv::projectPoints(X_G, cv::Mat(T_CG.rvec), cv::Mat(T_CG.tvec), cv::Mat(camera.K), camera.dist,
                    uv, jac);
  Linearisation lin;
  lin.r.resize(2 * n);
  lin.J.resize(2 * n, 3);
  lin.G.resize(2 * n, 6);
  const Eigen::Matrix2d dR = R * (Eigen::Matrix2d() << 0, -1, 1, 0).finished();  // d R(yaw)/d yaw
  for (int k = 0; k < n; ++k) {
    lin.r(2 * k) = uv[k].x - corners[k].uv.x;
    lin.r(2 * k + 1) = uv[k].y - corners[k].uv.y;
    Eigen::Matrix<double, 2, 3> du_dXC;  // = d u / d tvec
    for (int a = 0; a < 2; ++a) {
      for (int c = 0; c < 6; ++c) lin.G(2 * k + a, c) = jac.at<double>(2 * k + a, c);
      for (int c = 0; c < 3; ++c) du_dXC(a, c) = jac.at<double>(2 * k + a, 3 + c);
    }
    Eigen::Matrix3d dXG = Eigen::Matrix3d::Zero();  // columns: d X_G / d x, d y, d yaw
    dXG(0, 0) = 1.0;
    dXG(1, 1) = 1.0;
    dXG.block<2, 1>(0, 2) = dR * corners[k].p_B.head<2>();
    lin.J.block<2, 3>(2 * k, 0) = du_dXC * R_CG * dXG;
  }
  return lin;
}

// Closed-form start: corner rays meet their planes; 2-D Kabsch from B to G.
std::optional<SE2d> InitialPose(const std::vector<Corner>& corners, const CameraIntrinsics& camera,
                                const Eigen::Matrix3d& R_CG, const Eigen::Vector3d& t_CG) {
  std::vector<cv::Point2d> px, rays;
  for (const Corner& c : corners) px.push_back(c.uv);
  cv::undistortPoints(px, rays, cv::Mat(camera.K), camera.dist, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 50, 1e-12));
  const Eigen::Matrix3d R_GC = R_CG.transpose();
  const Eigen::Vector3d o_G = -R_GC * t_CG;
  const int n = static_cast<int>(corners.size());
  Eigen::MatrixXd P(2, n), Q(2, n);  // B points, G points
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d d_G = R_GC * Eigen::Vector3d(rays[k].x, rays[k].y, 1.0);
    if (!(std::abs(d_G.z()) > 1e-9)) return std::nullopt;
    const double s = (corners[k].p_B.z() - o_G.z()) / d_G.z();
    if (!(s > 0.0)) return std::nullopt;
    Q.col(k) = (o_G + s * d_G).head<2>();
    P.col(k) = corners[k].p_B.head<2>();
  }
  const Eigen::Vector2d mp = P.rowwise().mean(), mq = Q.rowwise().mean();
  const Eigen::Matrix2d S = (Q.colwise() - mq) * (P.colwise() - mp).transpose();
  // Rotation maximising trace(R^T S): yaw = atan2(S10 - S01, S00 + S11).
  const double yaw = std::atan2(S(1, 0) - S(0, 1), S(0, 0) + S(1, 1));
  const Eigen::Vector2d t = mq - Rotation2(yaw) * mp;
  return SE2d(t, yaw);
}

}  // namespace

std::optional<PlanarPnpResult> SolvePlanarPnp(const std::vector<TagDetection>& detections,
                                              const MarkerMap& markers,
                                              const CameraIntrinsics& camera,
                                              const ObjectPose& T_CG,
                                              const PlanarPnpOptions& options,
                                              bool include_ground_cov) {
  std::vector<Corner> corners;
  std::vector<int> ids;
  for (const TagDetection& d : detections) {
    const Marker* m = markers.Find(d.id);
    if (!m || m->frame != MarkerFrame::kBody) continue;
    const std::array<Eigen::Vector3d, 4> c = MarkerCorners(*m);
    for (int k = 0; k < 4; ++k)
      corners.push_back({static_cast<int>(ids.size()), c[k], AprilTagToOpenCvPixel(d.corners[k])});
    ids.push_back(d.id);
  }
  if (corners.empty()) return std::nullopt;
  const Eigen::Matrix3d R_CG = RotationOf(T_CG.rvec);
  const Eigen::Vector3d t_CG(T_CG.tvec[0], T_CG.tvec[1], T_CG.tvec[2]);
  std::vector<bool> used(ids.size(), true);
  const double thr2 = options.outlier_threshold_px * options.outlier_threshold_px;
  while (true) {
    std::vector<Corner> in;
    for (const Corner& c : corners)
      if (used[c.tag]) in.push_back(c);
    std::optional<SE2d> init = InitialPose(in, camera, R_CG, t_CG);
    if (!init) return std::nullopt;
    SE2d T = *init;
    int it = 0;
    Linearisation lin;
    for (; it < options.max_iterations; ++it) {
      lin = Linearise(in, T, camera, T_CG, R_CG);
      const Eigen::Vector3d delta = -(lin.J.transpose() * lin.J).ldlt().solve(lin.J.transpose() * lin.r);
      if (!delta.allFinite()) return std::nullopt;
      T = SE2d(T.x() + delta(0), T.y() + delta(1), T.yaw() + delta(2));
      if (delta.head<2>().norm() < 1e-10 && std::abs(delta(2)) < 1e-10) break;
    }
    lin = Linearise(in, T, camera, T_CG, R_CG);
    // Worst tag beyond the threshold.
    int worst = -1;
    double worst_e2 = thr2;
    for (size_t k = 0; k < in.size(); ++k) {
      const double e2 = lin.r.segment<2>(2 * k).squaredNorm();
      if (e2 > worst_e2) {
        worst_e2 = e2;
        worst = in[k].tag;
      }
    }
    int n_used = 0;
    for (bool u : used) n_used += u ? 1 : 0;
    if (worst >= 0 && n_used > 1) {
      used[worst] = false;
      continue;
    }
    PlanarPnpResult res;
    res.T_GB = T;
    res.iterations = it + 1;
    res.num_corners = static_cast<int>(in.size());
    res.rms_px = std::sqrt(lin.r.squaredNorm() / in.size());
    for (size_t t = 0; t < ids.size(); ++t)
      if (used[t]) res.tag_ids.push_back(ids[t]);
    const Eigen::Matrix3d JtJ = lin.J.transpose() * lin.J;
    const Eigen::Matrix3d JtJ_inv = JtJ.ldlt().solve(Eigen::Matrix3d::Identity());
    const double s2 = options.corner_sigma_px * options.corner_sigma_px;
    res.cov = s2 * JtJ_inv;
    res.own_cov = res.cov;
    const Eigen::Matrix<double, 3, Eigen::Dynamic> A = JtJ_inv * lin.J.transpose();
    res.ground_jacobian = A * lin.G;
    if (include_ground_cov) {
      const Eigen::Matrix<double, 3, 6>& AG = res.ground_jacobian;
      res.cov += AG * T_CG.cov * AG.transpose();
    }
    res.cov = 0.5 * (res.cov + res.cov.transpose());
    if (!res.cov.allFinite()) return std::nullopt;
    return res;
  }
}

}  // namespace ofsfuse::frontend
