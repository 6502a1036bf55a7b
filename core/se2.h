// SE(2): planar rigid transforms, templated on the scalar so that Ceres autodiff (ceres::Jet)
// can differentiate through every operation. A pose T_GB maps points of B into G:
// p_G = R(yaw) p_B + t.
//
// Twist coordinates xi = (rho_x, rho_y, theta) follow DESIGN.md: Exp(xi) = (V(theta) rho, theta)
// with V the SE(2) left Jacobian. Near theta = 0 the closed forms are replaced by Taylor series
// (smooth for Jets, exact to double precision below the branch threshold).
#pragma once

#include <cmath>

#include <Eigen/Core>

namespace ofsfuse {

template <typename T>
using Vec2 = Eigen::Matrix<T, 2, 1>;
template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Mat2 = Eigen::Matrix<T, 2, 2>;

constexpr double kPi = 3.14159265358979323846;

// Wraps an angle to (-pi, pi]. The only angle wrap in the project: everything else calls it.
// For Jets the derivative is 1 (floor is piecewise constant).
template <typename T>
T WrapAngle(const T& a) {
  using std::floor;
  const T two_pi = T(2.0 * kPi);
  // r in [-pi, pi), then -pi is mapped to +pi.
  T r = a - two_pi * floor((a + T(kPi)) / two_pi);
  if (r <= T(-kPi)) r += two_pi;
  return r;
}

template <typename T>
Mat2<T> Rotation2(const T& theta) {
  using std::cos;
  using std::sin;
  const T c = cos(theta), s = sin(theta);
  Mat2<T> R;
  R << c, -s, s, c;
  return R;
}

// Below this |theta| the series branches are used. The fourth-order series are exact to
// ~1e-22 here, and the closed forms would lose digits to cancellation in (1 - cos).
constexpr double kSmallAngle = 1e-3;

// Left Jacobian V(theta) = [a -b; b a], a = sin(theta)/theta, b = (1 - cos(theta))/theta.
template <typename T>
Mat2<T> LeftJacobianSE2(const T& theta) {
  using std::abs;
  using std::cos;
  using std::sin;
  T a, b;
  if (abs(theta) < T(kSmallAngle)) {
    const T t2 = theta * theta;
    a = T(1.0) - t2 / T(6.0) + t2 * t2 / T(120.0);
    b = theta / T(2.0) - theta * t2 / T(24.0) + theta * t2 * t2 / T(720.0);
  } else {
    a = sin(theta) / theta;
    b = (T(1.0) - cos(theta)) / theta;
  }
  Mat2<T> V;
  V << a, -b, b, a;
  return V;
}

// V(theta)^-1 = [c theta/2; -theta/2 c], c = (theta/2) cot(theta/2).
template <typename T>
Mat2<T> InverseLeftJacobianSE2(const T& theta) {
  using std::abs;
  using std::tan;
  const T half = theta / T(2.0);
  T c;
  if (abs(theta) < T(kSmallAngle)) {
    const T t2 = theta * theta;
    c = T(1.0) - t2 / T(12.0) - t2 * t2 / T(720.0);
  } else {
    c = half / tan(half);
  }
  Mat2<T> Vinv;
  Vinv << c, half, -half, c;
  return Vinv;
}

template <typename T>
class SE2 {
 public:
  SE2() : t_(T(0.0), T(0.0)), yaw_(T(0.0)) {}
  SE2(const T& x, const T& y, const T& yaw) : t_(x, y), yaw_(WrapAngle(yaw)) {}
  SE2(const Vec2<T>& t, const T& yaw) : t_(t), yaw_(WrapAngle(yaw)) {}

  // From a parameter block [x, y, yaw] (the layout every estimator uses).
  static SE2 FromArray(const T* p) { return SE2(p[0], p[1], p[2]); }
  void ToArray(T* p) const {
    p[0] = t_.x();
    p[1] = t_.y();
    p[2] = yaw_;
  }

  static SE2 Exp(const Vec3<T>& xi) {
    return SE2(LeftJacobianSE2(xi(2)) * xi.template head<2>(), xi(2));
  }

  Vec3<T> Log() const {
    Vec3<T> xi;
    xi.template head<2>() = InverseLeftJacobianSE2(yaw_) * t_;
    xi(2) = yaw_;
    return xi;
  }

  SE2 operator*(const SE2& o) const { return SE2(Rotation2(yaw_) * o.t_ + t_, yaw_ + o.yaw_); }
  Vec2<T> operator*(const Vec2<T>& p) const { return Rotation2(yaw_) * p + t_; }

  SE2 Inverse() const { return SE2(-(Rotation2(-yaw_) * t_), -yaw_); }

  // this^-1 * o: the pose of o expressed in this frame.
  SE2 Between(const SE2& o) const { return Inverse() * o; }

  const Vec2<T>& translation() const { return t_; }
  T x() const { return t_.x(); }
  T y() const { return t_.y(); }
  T yaw() const { return yaw_; }
  Mat2<T> rotation() const { return Rotation2(yaw_); }

  template <typename U>
  SE2<U> cast() const {
    return SE2<U>(U(t_.x()), U(t_.y()), U(yaw_));
  }

 private:
  Vec2<T> t_;
  T yaw_;  // always in (-pi, pi]
};

using SE2d = SE2<double>;

// Geodesic interpolation a * Exp(s * Log(a^-1 b)): the constant-twist motion from a (s = 0) to
// b (s = 1), the same assumption as the OFS count model.
template <typename T>
SE2<T> Interpolate(const SE2<T>& a, const SE2<T>& b, const T& s) {
  return a * SE2<T>::Exp(s * a.Between(b).Log());
}

}  // namespace ofsfuse
