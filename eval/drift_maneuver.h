// Drift by maneuver (issue 7, part 2): segment a smoothed run into still / pure translation /
// pure rotation / roto-translation and measure each sensor's drift per class. Values only.
//
// Segmentation, per epoch, on the smoothed body twist (Trajectory::vel_B = (vx, vy, wz) in B):
//   1. the twist is averaged over a centred window of smoothing_window_s (the per-epoch twist of
//      a smoother carries the count noise: at 100 Hz, 0.5 counts of 0.5 mm over three sensors is
//      ~14 mm/s per epoch; 0.5 s of averaging brings it to ~2 mm/s);
//   2. v = |(vx, vy)| (speed of B's origin), w = |wz|, u = w * rotation_radius_m (the speed the
//      rotation gives a sensor at the rig's radius, comparable with v);
//        still             v <  still_speed_m_s  and  w <  still_yaw_rate_rad_s
//        translation       v >= still_speed_m_s  and  (w < still_yaw_rate_rad_s or u < purity v)
//        rotation          w >= still_yaw_rate_rad_s and (v < still_speed_m_s or v < purity u)
//        roto-translation  otherwise (both above their thresholds, neither dominating)
//      The purity test keeps a slide whose smoothed yaw rate wobbles above the threshold (drift,
//      camera corrections) a translation. A rotation about a point other than B's origin moves
//      the origin, so it is roto-translation unless the point is within purity * radius.
//   3. runs shorter than min_run_s are merged into the preceding run (the ramps of a smooth slide
//      pass through the thresholds for an epoch or two).
//
// Drift per sensor per class, from the residual of the sensor's counts against the counts the
// smoothed motion predicts (DESIGN.md count model, no bias): per reading k of sensor i, with
// xi_k = Log(T_k-1^-1 T_k) of the smoothed poses, c_k = PredictCounts(sensor_i, xi_k), z_k the
// reading, r_k = z_k - c_k (counts), u_k the unit direction of motion (below), and the sensor's
// travel over the table d_k = k_i c_k . u_k (m):
//   lost counts     l_k = -r_k . u_k           (counts missing along the motion; > 0 = lost)
//   loss_per_m      sum l_k / sum d_k           counts lost per metre the sensor travels
//   loss_fraction   k_i sum l_k / sum d_k       the same as a fraction of the motion
//   loss_per_rad    sum l_k / sum theta_k sgn(theta_avg_k)   counts lost per radian of rotation
// The direction u_k (and sgn theta_avg_k) comes from the twist averaged over direction_window_s
// (PredictCounts of the centred moving average of xi), not from c_k itself, so that pose noise
// in a smoothed trajectory's per-epoch motion enters linearly (projecting on c_k / |c_k| adds
// n_k . (c_k + n_k) / |c_k + n_k| >= 0, a loss that is not there, for slow motion).
//
// On a smoothed trajectory the per-reading split of a common loss between the classes is the
// bias model's, not the data's: only the camera sees a loss all sensors share, and only as the
// motion between two fixes. Within a fix interval the smoother spreads it by its bias nodes
// (bias_dt_s), so a pure translation between two roto-translations inherits their larger loss
// (on lost-count runs, 1 Hz fixes, the ratios above overstated pure translation's loss by 10-80 %
// and understated roto-translation's by ~5 %). With interval_edges_s (the CLI: the fix times)
// loss_per_m is instead the interval regression L_j = sum_c D_jc R_c + e_j: L_j the counts lost
// over interval j (sum of l_k: well determined, the fixes pin both ends), D_jc the sensor's
// travel in class c during it; R by least squares over the intervals, 95 % CI from the
// heteroscedasticity-robust (sandwich) covariance with t_{m-p}, m intervals with travel and
// p classes with at least min_travel_m. loss_fraction = k_i R; loss_per_rad = R times the
// class's travel per radian. Classes with less travel keep NaN.
// and, from the fitted bias nodes (bias.csv), the bias growth per second: the mean of
// (u_{j+1} - u_j) / dt over node pairs whose interval lies in the class (u the scale error,
// 1/s, when the fit has one, else the additive bias, counts/s^2), per axis.
// Confidence intervals (95 %): ratio estimators with the cluster (batch-means) variance, because
// consecutive readings' errors are correlated. Clusters are the class's runs cut into pieces of
// at most cluster_s; with n clusters, R = sum L_g / sum D_g and
//   se^2 = n / (n - 1) sum_g (L_g - R D_g)^2 / (sum_g D_g)^2,   CI = R +- t_{0.975, n-1} se.
// With fewer than 2 clusters, or a denominator below the class's min_* (see options), the value
// is NaN.
#pragma once

#include <string>
#include <vector>

#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::eval {

enum class MotionClass { kStill = 0, kTranslation = 1, kRotation = 2, kRotoTranslation = 3 };
constexpr int kNumMotionClasses = 4;
std::string ToString(MotionClass c);  // "still" | "translation" | "rotation" | "roto-translation"

struct SegmentationOptions {
  // Speed of B's origin below which the body is not translating, m/s. Default 5 mm/s: a tenth of
  // the slowest slide the testbed makes (thesis phase 1: ~2.5 cm/s), 2.5x the averaged noise.
  double still_speed_m_s = 0.005;
  // Yaw rate below which the body is not rotating, rad/s. Default 0.01 (0.57 deg/s, ~40 % of the
  // phase1 rotation slides' 1.5 deg/s average; a sensor at 0.26 m then moves 2.6 mm/s).
  double still_yaw_rate_rad_s = 0.01;
  // Centred moving-average window of the twist, s. Default 0.5 s. <= 0: no averaging.
  double smoothing_window_s = 0.5;
  // Runs shorter than this are merged into the preceding run, s. Default 0.3 s.
  double min_run_s = 0.3;
  // Lever arm converting yaw rate into sensor speed, m. Default 0.26 (the sensors' distance from
  // B's origin on the thesis rig, tab. 5.1); the CLI takes the rig's mean |p_i|.
  double rotation_radius_m = 0.26;
  // A motion is pure when the other component's speed is below this fraction of the dominant
  // one. Default 0.25 (the other component moves a sensor less than a quarter as much).
  double purity = 0.25;
};

struct MotionSegment {
  MotionClass label = MotionClass::kStill;
  int first = 0, last = 0;  // epoch indices, inclusive
  double t_start = 0.0, t_end = 0.0;
};

// Label per epoch of traj (which must have velocity). Throws InputError without it.
std::vector<MotionClass> ClassifyMotion(const Trajectory& traj,
                                        const SegmentationOptions& options = {});
// Maximal runs of equal labels.
std::vector<MotionSegment> Segments(const Trajectory& traj,
                                    const std::vector<MotionClass>& labels);

struct RatioCi {
  double value = 0.0, lo = 0.0, hi = 0.0;  // NaN when not estimable
  int clusters = 0;
};

struct ClassDrift {
  int sensor = 0;
  MotionClass label = MotionClass::kStill;
  int readings = 0;
  double duration_s = 0.0, travel_m = 0.0, turn_rad = 0.0;
  RatioCi loss_per_m, loss_fraction, loss_per_rad, rate_x, rate_y;
  std::string bias_rate_unit;  // "1/s" (scale) or "counts/s^2" (additive); empty without bias
  RatioCi bias_rate_x, bias_rate_y;
};

struct DriftRateOptions {
  double cluster_s = 2.0;       // longest cluster of the batch-means variance, s
  // Centred window of the twist average that gives the direction of motion u_k, s. Default
  // 0.5 s (as SegmentationOptions::smoothing_window_s); <= 0: the per-epoch motion itself.
  double direction_window_s = 0.5;
  // Edges (s, increasing) of the intervals of the loss regression (see above; the CLI passes
  // the fix times). Fewer than 2: the per-class ratios.
  std::vector<double> interval_edges_s;
  double min_travel_m = 0.01;   // loss_per_m needs at least this sensor travel in the class
  double min_turn_rad = 0.02;   // loss_per_rad needs at least this body rotation in the class
  double min_duration_s = 1.0;  // rate_x/y and bias rates need this much time in the class
};

// traj: the smoothed trajectory on the epochs of log (same count, same t). labels: per epoch
// (ClassifyMotion). bias: the fitted bias nodes (may be empty). One entry per sensor per class
// (classes without readings included, with NaN values), sensor-major.
std::vector<ClassDrift> DriftByClass(const Rig& rig, const OfsLog& log, const Trajectory& traj,
                                     const std::vector<MotionClass>& labels,
                                     const std::vector<BiasSample>& bias,
                                     const DriftRateOptions& options = {});

// Student-t quantile (dof >= 1): exact for 1 and 2 dof, Cornish-Fisher (Abramowitz & Stegun
// 26.7.5, four terms) above; < 1.5e-3 relative at dof >= 3 for p = 0.975 (3.1786 for 3.1824 at dof 3).
double StudentTQuantile(double p, int dof);

}  // namespace ofsfuse::eval
