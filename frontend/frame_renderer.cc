#include "frontend/frame_renderer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <stdexcept>
#include <utility>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "frontend/apriltag_detector.h"
#include "frontend/camera_calibration.h"
#include "frontend/internal.h"

namespace ofsfuse::frontend {
namespace {

constexpr double kDeg = kPi / 180.0;

// Layer hit by a ray: index into textures_, or one of these.
constexpr int kPlate = -1;
constexpr int kTable = -2;

cv::Matx33d ToCv(const Eigen::Matrix3d& R) {
  cv::Matx33d m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m(i, j) = R(i, j);
  return m;
}

// Normalised rays (x/z, y/z) of OpenCV pixel positions, undistorted to ~1e-12 (the default 5
// iterations of cv::undistortPoints leave ~0.01 px at the image corners; the fixed-point
// iteration contracts by ~3 |k1| r^2 per step).
std::vector<cv::Point2d> Undistort(const std::vector<cv::Point2d>& px, const CameraIntrinsics& c) {
  std::vector<cv::Point2d> out;
  cv::undistortPoints(px, out, cv::Mat(c.K), c.dist, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 30, 1e-13));
  return out;
}

}  // namespace

CameraIntrinsics SeedCamera() {
  CameraIntrinsics c;
  const double f = 640.0 / std::tan(34.0 * kDeg);
  c.K = cv::Matx33d(f, 0.0, 639.5, 0.0, f, 359.5, 0.0, 0.0, 1.0);
  c.dist = (cv::Mat_<double>(1, 5) << -0.08, 0.02, 0.0005, -0.0003, 0.0);
  c.width = 1280;
  c.height = 720;
  return c;
}

Eigen::Isometry3d DownwardCameraPose(double height_m, double tilt_x_rad, double tilt_y_rad,
                                     double yaw_rad) {
  const Eigen::Matrix3d R_nominal = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
  Eigen::Isometry3d T_GC = Eigen::Isometry3d::Identity();
  T_GC.linear() = R_nominal * (Eigen::AngleAxisd(tilt_x_rad, Eigen::Vector3d::UnitX()) *
                               Eigen::AngleAxisd(tilt_y_rad, Eigen::Vector3d::UnitY()) *
                               Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()))
                                  .toRotationMatrix();
  T_GC.translation() = Eigen::Vector3d(0.0, 0.0, height_m);
  return T_GC;
}

void ToRvecTvec(const Eigen::Isometry3d& T_CG, cv::Vec3d* rvec, cv::Vec3d* tvec) {
  cv::Rodrigues(ToCv(T_CG.linear()), *rvec);
  *tvec = cv::Vec3d(T_CG.translation().x(), T_CG.translation().y(), T_CG.translation().z());
}

Eigen::Isometry3d FromRvecTvec(const cv::Vec3d& rvec, const cv::Vec3d& tvec) {
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) T.linear()(i, j) = R(i, j);
    T.translation()(i) = tvec[i];
  }
  return T;
}

MarkerMap TestbedMarkers(double body_height_m) {
  MarkerMap map;
  map.family = "tag36h11";
  auto add = [&](int id, double size, MarkerFrame f, double x, double y, double z, double yaw) {
    map.tags.push_back({id, size, f, Eigen::Vector3d(x, y, z), yaw});
  };
  add(0, 0.08, MarkerFrame::kGround, -0.72, -0.38, 0.0, 0.0);
  add(1, 0.08, MarkerFrame::kGround, 0.72, -0.38, 0.0, 0.3);
  add(2, 0.08, MarkerFrame::kGround, 0.72, 0.38, 0.0, -1.0);
  add(3, 0.08, MarkerFrame::kGround, -0.72, 0.38, 0.0, 2.0);
  for (int k = 0; k < 3; ++k) {
    const double a = kPi / 2.0 + k * 2.0 * kPi / 3.0;
    add(10 + k, 0.07, MarkerFrame::kBody, 0.09 * std::cos(a), 0.09 * std::sin(a), body_height_m,
        a - kPi / 2.0);
  }
  return map;
}

MarkerMap FormationMarkers(const std::vector<std::string>& robots, double body_height_m) {
  MarkerMap map;
  map.family = "tag36h11";
  map.robots = robots;
  auto add = [&](int id, double size, MarkerFrame f, double x, double y, double z, double yaw,
                 const std::string& robot) {
    map.tags.push_back({id, size, f, Eigen::Vector3d(x, y, z), yaw, robot});
  };
  add(0, 0.12, MarkerFrame::kGround, -1.25, -0.68, 0.0, 0.0, "");
  add(1, 0.12, MarkerFrame::kGround, 1.25, -0.68, 0.0, 0.3, "");
  add(2, 0.12, MarkerFrame::kGround, 1.25, 0.68, 0.0, -1.0, "");
  add(3, 0.12, MarkerFrame::kGround, -1.25, 0.68, 0.0, 2.0, "");
  for (size_t r = 0; r < robots.size(); ++r) {
    for (int k = 0; k < 3; ++k) {
      const double a = kPi / 2.0 + k * 2.0 * kPi / 3.0;
      add(10 + 3 * static_cast<int>(r) + k, 0.08, MarkerFrame::kBody, 0.10 * std::cos(a),
          0.10 * std::sin(a), body_height_m, a - kPi / 2.0, robots[r]);
    }
  }
  return map;
}

FrameRenderer::FrameRenderer(const CameraIntrinsics& camera, const Eigen::Isometry3d& T_GC,
                             const MarkerMap& markers, const RenderOptions& options)
    : camera_(camera), T_GC_(T_GC), markers_(markers), options_(options) {
  if (camera_.width <= 0 || camera_.height <= 0)
    throw InputError("FrameRenderer: camera image size must be positive");
  if (options_.supersample < 1)
    throw InputError("FrameRenderer: supersample must be >= 1, got " +
                     std::to_string(options_.supersample));
  const AprilTagFamily family(markers_.family);
  const int total = TagTotalWidthCells(family), border = TagBorderWidthCells(family);
  if (markers_.robots.size() > static_cast<size_t>(kMaxRobots))
    throw InputError("FrameRenderer: at most " + std::to_string(kMaxRobots) + " robots, got " +
                     std::to_string(markers_.robots.size()));
  plate_z_.assign(std::max<size_t>(1, markers_.robots.size()), 0.0);
  for (const Marker& m : markers_.tags) {
    TagTexture t;
    t.marker = &m;
    if (!m.robot.empty()) {
      t.robot = static_cast<int>(std::find(markers_.robots.begin(), markers_.robots.end(), m.robot) -
                                 markers_.robots.begin());
    }
    if (m.frame == MarkerFrame::kBody) plate_z_[t.robot] = std::max(plate_z_[t.robot], m.position.z());
    t.bits = RenderTag(family, m.id);
    t.cell_m = m.size_m / border;
    t.half_total = 0.5 * total * t.cell_m;
    textures_.push_back(t);
  }
  // Body tags first: they are the top layer.
  std::stable_partition(textures_.begin(), textures_.end(),
                        [](const TagTexture& t) { return t.marker->frame == MarkerFrame::kBody; });

  // Exact rays on a grid of every kStep-th pixel corner, bilinearly interpolated in between: the
  // interpolation error is ~ kStep^2 / 8 times the second derivative of the ray map, below
  // 1e-3 px for a mild lens (k1 = -0.08: ~7e-4 px at the image corners), at 1/16 of the cost.
  constexpr int kStep = 4;
  const int W = camera_.width, H = camera_.height;
  const int GW = (W + kStep - 1) / kStep + 1, GH = (H + kStep - 1) / kStep + 1;
  std::vector<cv::Point2d> grid;
  grid.reserve(static_cast<size_t>(GW) * GH);
  for (int j = 0; j < GH; ++j)
    for (int i = 0; i < GW; ++i) grid.emplace_back(i * kStep - 0.5, j * kStep - 0.5);
  const std::vector<cv::Point2d> rays = Undistort(grid, camera_);
  corner_rays_.create(H + 1, W + 1, CV_64FC2);
  for (int j = 0; j <= H; ++j) {
    const int gj = std::min(j / kStep, GH - 2);
    const double fy = double(j - gj * kStep) / kStep;
    for (int i = 0; i <= W; ++i) {
      const int gi = std::min(i / kStep, GW - 2);
      const double fx = double(i - gi * kStep) / kStep;
      const cv::Point2d& a = rays[static_cast<size_t>(gj) * GW + gi];
      const cv::Point2d& b = rays[static_cast<size_t>(gj) * GW + gi + 1];
      const cv::Point2d& c = rays[static_cast<size_t>(gj + 1) * GW + gi];
      const cv::Point2d& d = rays[static_cast<size_t>(gj + 1) * GW + gi + 1];
      const cv::Point2d r = (1 - fy) * ((1 - fx) * a + fx * b) + fy * ((1 - fx) * c + fx * d);
      corner_rays_.at<cv::Vec2d>(j, i) = cv::Vec2d(r.x, r.y);
    }
  }

  gain_.create(H, W, CV_32F);
  const double cx = camera_.K(0, 2), cy = camera_.K(1, 2);
  const double half_diag2 = 0.25 * (double(W) * W + double(H) * H);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const double r2 = ((u - cx) * (u - cx) + (v - cy) * (v - cy)) / half_diag2;
      gain_.at<float>(v, u) = static_cast<float>(
          (1.0 + options_.gradient_x * (u - cx) / W + options_.gradient_y * (v - cy) / H) *
          (1.0 - options_.vignetting * r2));
    }
}

double FrameRenderer::Radiance(double xn, double yn, const SE2d* T_GB) const {
  const Eigen::Vector3d d_G = T_GC_.linear() * Eigen::Vector3d(xn, yn, 1.0);
  const Eigen::Vector3d& o_G = T_GC_.translation();
  // Point where the ray meets the horizontal plane z = h (the camera looks down: d_G.z < 0).
  auto on_plane = [&](double h) -> Eigen::Vector2d {
    const double s = (h - o_G.z()) / d_G.z();
    return (o_G + s * d_G).head<2>();
  };
  const int n = static_cast<int>(plate_z_.size());
  std::array<SE2d, kMaxRobots> T_BG;
  for (int i = 0; i < n; ++i) T_BG[i] = T_GB[i].Inverse();
  // The robots' plates (discs about B's origin at the body tags' height; robots never overlap).
  auto on_plate = [&]() {
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d p_B = T_BG[i] * on_plane(plate_z_[i]);
      if (p_B.norm() <= options_.plate_radius_m) return true;
    }
    return false;
  };
  bool has_body = false;
  for (const TagTexture& t : textures_) {
    const Marker& m = *t.marker;
    const bool body = m.frame == MarkerFrame::kBody;
    if (!body && has_body && options_.plate_radius_m > 0.0) {
      // All body tags are behind us: the plates lie between them and the ground.
      if (on_plate()) return options_.plate;
      has_body = false;
    }
    if (body) has_body = true;
    Eigen::Vector2d p = on_plane(m.position.z());
    if (body) p = T_BG[t.robot] * p;
    // Tag frame: rotate by -yaw about the tag centre.
    const Eigen::Vector2d q = Rotation2(-m.yaw_rad) * (p - m.position.head<2>());
    if (std::abs(q.x()) >= t.half_total || std::abs(q.y()) >= t.half_total) continue;
    // Canonical image: columns along +x_tag, rows along -y_tag.
    const int col = std::clamp(int(std::floor((q.x() + t.half_total) / t.cell_m)), 0, t.bits.cols - 1);
    const int row = std::clamp(int(std::floor((t.half_total - q.y()) / t.cell_m)), 0, t.bits.rows - 1);
    return t.bits.at<uint8_t>(row, col) > 127 ? options_.paper_white : options_.ink_black;
  }
  if (has_body && options_.plate_radius_m > 0.0 && on_plate()) return options_.plate;
  return options_.table;
}

std::vector<cv::Point2d> FrameRenderer::ProjectCorners(const Marker& marker,
                                                       const SE2d& T_GB) const {
  std::vector<cv::Point3d> p_G;
  for (const Eigen::Vector3d& c : MarkerCorners(marker)) {
    Eigen::Vector3d g = c;
    if (marker.frame == MarkerFrame::kBody) g.head<2>() = T_GB * c.head<2>();
    p_G.emplace_back(g.x(), g.y(), g.z());
  }
  cv::Vec3d rvec, tvec;
  ToRvecTvec(T_GC_.inverse(), &rvec, &tvec);
  std::vector<cv::Point2d> px;
  cv::projectPoints(p_G, rvec, tvec, cv::Mat(camera_.K), camera_.dist, px);
  return px;
}

cv::Mat FrameRenderer::RenderIdeal(const SE2d& T_GB) const {
  CheckRobots(1);
  return RenderIdealAt(&T_GB);
}

cv::Mat FrameRenderer::RenderIdealRobots(const std::vector<SE2d>& T_GB) const {
  CheckRobots(T_GB.size());
  return RenderIdealAt(T_GB.data());
}

void FrameRenderer::CheckRobots(size_t poses) const {
  if (poses != plate_z_.size())
    throw InputError("FrameRenderer: " + std::to_string(poses) + " body poses for a marker map of " +
                     std::to_string(plate_z_.size()) + " robot(s)");
}

cv::Mat FrameRenderer::RenderIdealAt(const SE2d* T_GB) const {
  const int W = camera_.width, H = camera_.height, ss = options_.supersample;
  cv::Mat radiance(H, W, CV_32F, cv::Scalar(options_.table));
  // Pixels that can differ from the table: the projected bounding boxes of the tags (their whole
  // canonical image) and of the plate, each with a 2 px margin.
  cv::Mat mask(H, W, CV_8U, cv::Scalar(0));
  cv::Vec3d rvec, tvec;
  ToRvecTvec(T_GC_.inverse(), &rvec, &tvec);
  auto mark = [&](const std::vector<cv::Point3d>& p_G) {
    std::vector<cv::Point2d> px;
    cv::projectPoints(p_G, rvec, tvec, cv::Mat(camera_.K), camera_.dist, px);
    double u0 = 1e9, u1 = -1e9, v0 = 1e9, v1 = -1e9;
    for (const cv::Point2d& q : px) {
      u0 = std::min(u0, q.x);
      u1 = std::max(u1, q.x);
      v0 = std::min(v0, q.y);
      v1 = std::max(v1, q.y);
    }
    const int a0 = std::max(0, int(std::floor(u0)) - 2), a1 = std::min(W - 1, int(std::ceil(u1)) + 2);
    const int b0 = std::max(0, int(std::floor(v0)) - 2), b1 = std::min(H - 1, int(std::ceil(v1)) + 2);
    if (a0 <= a1 && b0 <= b1) mask(cv::Range(b0, b1 + 1), cv::Range(a0, a1 + 1)).setTo(255);
  };
  std::vector<bool> has_body(plate_z_.size(), false);
  for (const TagTexture& t : textures_) {
    const Marker& m = *t.marker;
    std::vector<cv::Point3d> p_G;
    // The outline of the whole tag image, sampled along its edges so that distortion cannot
    // bulge it out of the box.
    for (int k = 0; k < 16; ++k) {
      const double s = -1.0 + (k % 4) * 2.0 / 3.0;
      const int side = k / 4;
      const double a = side == 0 ? s : side == 1 ? 1.0 : side == 2 ? -s : -1.0;
      const double b = side == 0 ? -1.0 : side == 1 ? s : side == 2 ? 1.0 : -s;
      Eigen::Vector2d q = m.position.head<2>() +
                          Rotation2(m.yaw_rad) * Eigen::Vector2d(a, b) * t.half_total;
      if (m.frame == MarkerFrame::kBody) {
        q = T_GB[t.robot] * q;
        has_body[t.robot] = true;
      }
      p_G.emplace_back(q.x(), q.y(), m.position.z());
    }
    mark(p_G);
  }
  for (size_t i = 0; i < plate_z_.size(); ++i) {
    if (!has_body[i] || !(options_.plate_radius_m > 0.0)) continue;
    std::vector<cv::Point3d> p_G;
    for (int k = 0; k < 32; ++k) {
      // Circumscribed 32-gon: radius / cos(pi/32).
      const double a = 2.0 * kPi * k / 32.0, r = options_.plate_radius_m / std::cos(kPi / 32.0);
      const Eigen::Vector2d q = T_GB[i] * Eigen::Vector2d(r * std::cos(a), r * std::sin(a));
      p_G.emplace_back(q.x(), q.y(), plate_z_[i]);
    }
    mark(p_G);
  }
  const double inv = 1.0 / (double(ss) * ss);
  for (int v = 0; v < H; ++v) {
    const uint8_t* mrow = mask.ptr<uint8_t>(v);
    const cv::Vec2d* r0 = corner_rays_.ptr<cv::Vec2d>(v);
    const cv::Vec2d* r1 = corner_rays_.ptr<cv::Vec2d>(v + 1);
    float* out = radiance.ptr<float>(v);
    for (int u = 0; u < W; ++u) {
      if (!mrow[u]) continue;
      const cv::Vec2d &c00 = r0[u], &c10 = r0[u + 1], &c01 = r1[u], &c11 = r1[u + 1];
      double sum = 0.0;
      for (int b = 0; b < ss; ++b) {
        const double fy = (b + 0.5) / ss;
        for (int a = 0; a < ss; ++a) {
          const double fx = (a + 0.5) / ss;
          const cv::Vec2d r = (1 - fy) * ((1 - fx) * c00 + fx * c10) + fy * ((1 - fx) * c01 + fx * c11);
          sum += Radiance(r[0], r[1], T_GB);
        }
      }
      out[u] = static_cast<float>(sum * inv);
    }
  }
  return radiance.mul(gain_);
}

cv::Mat FrameRenderer::Render(const SE2d& T_GB, std::uint64_t frame_index) const {
  return Finish(RenderIdeal(T_GB), frame_index);
}

cv::Mat FrameRenderer::RenderRobots(const std::vector<std::vector<SE2d>>& exposure,
                                    std::uint64_t frame_index) const {
  if (exposure.empty()) throw InputError("FrameRenderer::RenderRobots: no poses over the exposure");
  cv::Mat sum = RenderIdealRobots(exposure.front());
  for (size_t i = 1; i < exposure.size(); ++i) sum += RenderIdealRobots(exposure[i]);
  if (exposure.size() > 1) sum *= 1.0 / static_cast<double>(exposure.size());
  return Finish(sum, frame_index);
}

cv::Mat FrameRenderer::Render(const std::vector<SE2d>& exposure, std::uint64_t frame_index) const {
  if (exposure.empty()) throw InputError("FrameRenderer::Render: no pose over the exposure");
  cv::Mat sum = RenderIdeal(exposure.front());
  for (size_t i = 1; i < exposure.size(); ++i) sum += RenderIdeal(exposure[i]);
  if (exposure.size() > 1) sum *= 1.0 / static_cast<double>(exposure.size());
  return Finish(sum, frame_index);
}

cv::Mat FrameRenderer::Finish(cv::Mat img, std::uint64_t frame_index) const {
  if (options_.gain_sd > 0.0 || options_.offset_sd > 0.0) {
    // Its own stream, so that the noise realisation does not depend on the lighting.
    std::seed_seq lseq{static_cast<std::uint32_t>(options_.seed),
                       static_cast<std::uint32_t>(options_.seed >> 32),
                       static_cast<std::uint32_t>(frame_index),
                       static_cast<std::uint32_t>(frame_index >> 32), 0x11947u};
    std::mt19937_64 lrng(lseq);
    std::normal_distribution<double> n(0.0, 1.0);
    const double gain = std::max(0.05, 1.0 + options_.gain_sd * n(lrng));
    const double offset = options_.offset_sd * n(lrng);
    img.convertTo(img, CV_32F, gain, offset);
  }
  if (options_.blur_sigma_px > 0.0)
    cv::GaussianBlur(img, img, cv::Size(0, 0), options_.blur_sigma_px, options_.blur_sigma_px,
                     cv::BORDER_REPLICATE);
  cv::Mat out(img.size(), CV_8U);
  std::seed_seq seq{static_cast<std::uint32_t>(options_.seed),
                    static_cast<std::uint32_t>(options_.seed >> 32),
                    static_cast<std::uint32_t>(frame_index),
                    static_cast<std::uint32_t>(frame_index >> 32)};
  std::mt19937_64 rng(seq);
  std::normal_distribution<double> noise(0.0, 1.0);
  const bool noisy = options_.noise_sigma > 0.0;
  for (int v = 0; v < img.rows; ++v) {
    const float* in = img.ptr<float>(v);
    uint8_t* o = out.ptr<uint8_t>(v);
    for (int u = 0; u < img.cols; ++u) {
      const double x = in[u] + (noisy ? options_.noise_sigma * noise(rng) : 0.0);
      o[u] = static_cast<uint8_t>(std::clamp(std::lround(x), 0L, 255L));
    }
  }
  return out;
}

std::vector<int> FrameRenderer::VisibleTags(const SE2d& T_GB) const {
  CheckRobots(1);
  return VisibleTagsAt(&T_GB);
}

std::vector<int> FrameRenderer::VisibleTagsRobots(const std::vector<SE2d>& T_GB) const {
  CheckRobots(T_GB.size());
  return VisibleTagsAt(T_GB.data());
}

std::vector<int> FrameRenderer::VisibleTagsAt(const SE2d* T_GB) const {
  std::vector<int> ids;
  const double margin = 2.0;
  for (const TagTexture& t : textures_) {
    const Marker& m = *t.marker;
    const std::vector<cv::Point2d> px = ProjectCorners(m, T_GB[t.robot]);
    bool ok = true;
    for (const cv::Point2d& q : px)
      ok = ok && q.x >= margin - 0.5 && q.y >= margin - 0.5 && q.x <= camera_.width - 0.5 - margin &&
           q.y <= camera_.height - 0.5 - margin;
    if (!ok) continue;
    if (m.frame == MarkerFrame::kGround) {
      // Covered when a corner's ray hits something brighter or darker than this tag first:
      // compare with the radiance of the scene without this tag's layer, i.e. test the layers
      // above (body tags and plate) directly.
      const std::vector<cv::Point2d> rays = Undistort(px, camera_);
      for (const cv::Point2d& r : rays) {
        const Eigen::Vector3d d_G = T_GC_.linear() * Eigen::Vector3d(r.x, r.y, 1.0);
        const Eigen::Vector3d& o_G = T_GC_.translation();
        for (const TagTexture& b : textures_) {
          if (b.marker->frame != MarkerFrame::kBody) continue;
          const SE2d T_BG = T_GB[b.robot].Inverse();
          const double s = (b.marker->position.z() - o_G.z()) / d_G.z();
          const Eigen::Vector2d q = Rotation2(-b.marker->yaw_rad) *
                                    (T_BG * (o_G + s * d_G).head<2>() - b.marker->position.head<2>());
          if (std::abs(q.x()) < b.half_total && std::abs(q.y()) < b.half_total) ok = false;
        }
        for (size_t i = 0; i < plate_z_.size(); ++i) {
          const double s = (plate_z_[i] - o_G.z()) / d_G.z();
          if (options_.plate_radius_m > 0.0 &&
              (T_GB[i].Inverse() * (o_G + s * d_G).head<2>()).norm() <=
                  options_.plate_radius_m + 0.005)
            ok = false;
        }
      }
    }
    if (ok) ids.push_back(m.id);
  }
  std::sort(ids.begin(), ids.end());
  return ids;
}

RenderedRunFiles RenderRunFrames(const std::string& dir, const FrameRenderer& renderer,
                                 const std::vector<std::pair<double, SE2d>>& poses,
                                 std::ostream* log, const RenderedRunOptions& run) {
  namespace fs = std::filesystem;
  if (!run.exposure.empty() && run.exposure.size() != poses.size())
    throw InputError("RenderRunFrames: " + std::to_string(run.exposure.size()) +
                     " exposure lists for " + std::to_string(poses.size()) + " poses");
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "frames", ec);
  if (ec) throw std::runtime_error(dir + "/frames: cannot create: " + ec.message());
  int n_body = 0, n_ground = 0;
  for (const Marker& m : renderer.markers().tags) (m.frame == MarkerFrame::kBody ? n_body : n_ground)++;
  std::vector<RenderedFrame> frames;
  std::string csv = "t,file\n", truth = "t,x,y,yaw\n";
  char buf[160];
  for (size_t k = 0; k < poses.size(); ++k) {
    RenderedFrame f;
    f.t = poses[k].first;
    f.T_GB = poses[k].second;
    std::snprintf(buf, sizeof(buf), "frames/%06zu.png", k);
    f.file = buf;
    for (int id : renderer.VisibleTags(f.T_GB)) {
      const Marker* m = renderer.markers().Find(id);
      (m->frame == MarkerFrame::kBody ? f.body_tags_visible : f.ground_tags_visible)++;
    }
    const cv::Mat img = run.exposure.empty() || run.exposure[k].size() <= 1
                            ? renderer.Render(f.T_GB, k)
                            : renderer.Render(run.exposure[k], k);
    const std::string path = (fs::path(dir) / f.file).string();
    if (!cv::imwrite(path, img)) throw std::runtime_error(path + ": cannot write");
    std::snprintf(buf, sizeof(buf), "%.9g,%s\n", f.t, f.file.c_str());
    csv += buf;
    std::snprintf(buf, sizeof(buf), "%.9g,%.9g,%.9g,%.12g\n", f.t, f.T_GB.x(), f.T_GB.y(),
                  f.T_GB.yaw());
    truth += buf;
    if (log) {
      std::snprintf(buf, sizeof(buf), "[%zu/%zu] t=%.3f: body tags %d/%d, ground tags %d/%d\n",
                    k + 1, poses.size(), f.t, f.body_tags_visible, n_body, f.ground_tags_visible,
                    n_ground);
      *log << buf;
      if (f.body_tags_visible == 0 || f.ground_tags_visible == 0)
        *log << "warning: " << f.file << " (t=" << f.t << "): no "
             << (f.body_tags_visible == 0 ? "body" : "ground") << " tag in view, no fix expected\n";
      log->flush();
    }
    frames.push_back(f);
  }
  return {std::move(frames), std::move(csv), std::move(truth),
          CameraYamlText(run.written_camera ? *run.written_camera : renderer.camera()),
          FormatMarkersYaml(run.written_markers ? *run.written_markers : renderer.markers())};
}

std::vector<RenderedFrame> WriteRenderedRun(const std::string& dir, const FrameRenderer& renderer,
                                            const std::vector<std::pair<double, SE2d>>& poses,
                                            std::ostream* log, const RenderedRunOptions& options) {
  namespace fs = std::filesystem;
  RenderedRunFiles run = RenderRunFrames(dir, renderer, poses, log, options);
  internal::WriteFileAtomic((fs::path(dir) / "frames.csv").string(), run.frames_csv);
  internal::WriteFileAtomic((fs::path(dir) / "frames_truth.csv").string(), run.frames_truth_csv);
  internal::WriteFileAtomic((fs::path(dir) / "camera.yaml").string(), run.camera_yaml);
  internal::WriteFileAtomic((fs::path(dir) / "markers.yaml").string(), run.markers_yaml);
  return std::move(run.frames);
}

namespace {

int VideoFourcc(const std::string& codec) {
  if (codec == "ffv1") return cv::VideoWriter::fourcc('F', 'F', 'V', '1');
  if (codec == "mjpg") return cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
  throw InputError("--video-codec: expected ffv1 or mjpg, got '" + codec + "'");
}

std::filesystem::path PartialVideoPath(const std::filesystem::path& target) {
  return target.parent_path() /
         ("." + target.stem().string() + ".partial" + target.extension().string());
}

// Opens `writer` on `temp`; InputError naming the alternative when this build cannot.
void OpenVideoWriter(cv::VideoWriter* writer, const std::filesystem::path& temp,
                     const std::string& video_path, const std::string& codec, double fps,
                     cv::Size size) {
  if (!writer->open(temp.string(), cv::CAP_FFMPEG, VideoFourcc(codec), fps, size,
                    /*isColor=*/false) ||
      !writer->isOpened()) {
    std::error_code ec;
    std::filesystem::remove(temp, ec);
    throw InputError(video_path + ": this OpenCV build cannot write " + codec + " into '" +
                     std::filesystem::path(video_path).extension().string() +
                     "' (FFmpeg backend); try --video-codec " + (codec == "ffv1" ? "mjpg" : "ffv1") +
                     " or a .mkv / .avi name");
  }
}

}  // namespace

void CheckVideoWritable(const std::string& video_path, const std::string& codec) {
  const std::filesystem::path temp = PartialVideoPath(video_path);
  std::error_code ec;
  std::filesystem::create_directories(temp.parent_path().empty() ? "." : temp.parent_path(), ec);
  cv::VideoWriter writer;
  OpenVideoWriter(&writer, temp, video_path, codec, 10.0, cv::Size(64, 64));
  writer.write(cv::Mat(64, 64, CV_8UC1, cv::Scalar(128)));
  writer.release();
  std::filesystem::remove(temp, ec);
}

void WriteRenderedVideo(const std::string& dir, const std::vector<RenderedFrame>& frames,
                        const std::string& video_path, const std::string& codec) {
  namespace fs = std::filesystem;
  if (frames.empty()) throw InputError(video_path + ": no frames to write");
  const double span = frames.back().t - frames.front().t;
  const double fps = frames.size() > 1 && span > 0.0 ? (frames.size() - 1) / span : 1.0;
  const fs::path target(video_path);
  const fs::path temp = PartialVideoPath(target);
  cv::Mat first = cv::imread((fs::path(dir) / frames.front().file).string(), cv::IMREAD_GRAYSCALE);
  if (first.empty()) throw std::runtime_error(frames.front().file + ": cannot read back");
  cv::VideoWriter writer;
  OpenVideoWriter(&writer, temp, video_path, codec, fps, first.size());
  for (size_t k = 0; k < frames.size(); ++k) {
    const cv::Mat img =
        k == 0 ? first : cv::imread((fs::path(dir) / frames[k].file).string(), cv::IMREAD_GRAYSCALE);
    if (img.empty()) throw std::runtime_error(frames[k].file + ": cannot read back");
    writer.write(img);
  }
  writer.release();
  std::error_code ec;
  fs::rename(temp, target, ec);
  if (ec) throw std::runtime_error(video_path + ": cannot rename the video into place: " + ec.message());
}

}  // namespace ofsfuse::frontend
