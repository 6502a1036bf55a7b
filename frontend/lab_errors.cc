#include "frontend/lab_errors.h"

#include <random>

namespace ofsfuse::frontend {
namespace {

// Independent streams per source (so a scale of 0 for one leaves the others' draws unchanged).
std::mt19937_64 Stream(std::uint64_t seed, std::uint32_t source) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                    0x1ab0e77u, source};
  return std::mt19937_64(seq);
}

}  // namespace

LabErrorOptions IdealLab() {
  LabErrorOptions o;
  o.calibration = o.survey = o.placement = o.blur = o.lighting = 0.0;
  return o;
}

CameraIntrinsics RenderIntrinsics(const CameraIntrinsics& nominal, const LabErrorOptions& lab) {
  CameraIntrinsics c = nominal;
  c.dist = nominal.dist.clone();
  std::mt19937_64 rng = Stream(lab.seed, 1);
  std::normal_distribution<double> n(0.0, 1.0);
  const double dfx = n(rng), dfy = n(rng), dcx = n(rng), dcy = n(rng), dk1 = n(rng);
  const double s = lab.calibration;
  c.K(0, 0) += s * lab.fx_sd_px * dfx;
  c.K(1, 1) += s * lab.fy_sd_px * dfy;
  c.K(0, 2) += s * lab.cx_sd_px * dcx;
  c.K(1, 2) += s * lab.cy_sd_px * dcy;
  if (c.dist.total() > 0) c.dist.at<double>(0) += s * lab.k1_sd * dk1;
  return c;
}

MarkerMap TrueMarkers(const MarkerMap& surveyed, const LabErrorOptions& lab) {
  MarkerMap map = surveyed;
  std::mt19937_64 ground = Stream(lab.seed, 2), body = Stream(lab.seed, 3);
  std::normal_distribution<double> n(0.0, 1.0);
  for (Marker& m : map.tags) {
    if (m.frame == MarkerFrame::kGround) {
      const double dx = n(ground), dy = n(ground), dyaw = n(ground);
      m.position.x() += lab.survey * lab.ground_sd_m * dx;
      m.position.y() += lab.survey * lab.ground_sd_m * dy;
      m.yaw_rad += lab.survey * lab.ground_yaw_sd_rad * dyaw;
    } else {
      const double dx = n(body), dy = n(body), dyaw = n(body), dz = n(body);
      m.position.x() += lab.placement * lab.body_sd_m * dx;
      m.position.y() += lab.placement * lab.body_sd_m * dy;
      m.position.z() += lab.placement * lab.body_height_sd_m * dz;
      m.yaw_rad += lab.placement * lab.body_yaw_sd_rad * dyaw;
    }
  }
  return map;
}

double ExposureTime(const LabErrorOptions& lab) { return lab.exposure_s * lab.blur; }

}  // namespace ofsfuse::frontend
