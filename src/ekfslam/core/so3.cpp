#include "ekfslam/core/so3.hpp"

#include <Eigen/Geometry>
#include <cmath>

namespace ekfslam::so3 {
namespace {

// The four scalar functions of the angle that Rodrigues' formula and the SO(3)
// Jacobians are built from. Each has a closed form that loses precision (or divides
// by zero) at small angles, so below a threshold a Taylor series is used; the
// thresholds are chosen so that both forms agree to ~1e-15 relative at the switch.

// sin(t) / t. No cancellation: the series is needed only to avoid 0/0.
double sin_over_angle(double angle) {
  if (angle < 1e-4) return 1.0 - angle * angle / 6.0;  // next term t^4/120 < 1e-18
  return std::sin(angle) / angle;
}

// (1 - cos t) / t^2, written as 2 sin^2(t/2) / t^2 so it does not cancel.
double one_minus_cos_over_angle_squared(double angle) {
  if (angle < 1e-4) return 0.5 - angle * angle / 24.0;
  const double half_sine = std::sin(0.5 * angle);
  return 2.0 * half_sine * half_sine / (angle * angle);
}

// (t - sin t) / t^3 = sum_k (-1)^k t^(2k) / (2k+3)!.
double angle_minus_sin_over_angle_cubed(double angle) {
  if (angle < 0.25) {
    const double t2 = angle * angle;
    return 1.0 / 6.0 -
           t2 * (1.0 / 120.0 -
                 t2 * (1.0 / 5040.0 -
                       t2 * (1.0 / 362880.0 - t2 * (1.0 / 39916800.0 - t2 / 6227020800.0))));
  }
  return (angle - std::sin(angle)) / (angle * angle * angle);
}

// 1/t^2 - (1 + cos t) / (2 t sin t) = (1 - (t/2) cot(t/2)) / t^2, the coefficient of
// hat(r)^2 in the inverse Jacobians; from the Laurent series of cot.
double inverse_jacobian_coefficient(double angle) {
  if (angle < 0.1) {
    const double t2 = angle * angle;
    return 1.0 / 12.0 +
           t2 * (1.0 / 720.0 + t2 * (1.0 / 30240.0 + t2 * (1.0 / 1209600.0 + t2 / 47900160.0)));
  }
  // cot(t/2) directly rather than (1 + cos t) / sin t, which is 0/0 near t = pi.
  const double half = 0.5 * angle;
  return 1.0 / (angle * angle) - std::cos(half) / (2.0 * angle * std::sin(half));
}

}  // namespace

Eigen::Matrix3d hat(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0.0, -v.z(), v.y(),  //
      v.z(), 0.0, -v.x(),   //
      -v.y(), v.x(), 0.0;
  return m;
}

Eigen::Vector3d vee(const Eigen::Matrix3d& m) {
  return 0.5 * Eigen::Vector3d(m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1));
}

Eigen::Matrix3d exp(const Eigen::Vector3d& rotation_vector) {
  const double angle = rotation_vector.norm();
  const Eigen::Matrix3d r_hat = hat(rotation_vector);
  return Eigen::Matrix3d::Identity() + sin_over_angle(angle) * r_hat +
         one_minus_cos_over_angle_squared(angle) * r_hat * r_hat;
}

Eigen::Vector3d log(const Eigen::Matrix3d& rotation) {
  // Through the unit quaternion: Eigen's conversion (Shepperd's method) picks the
  // best-conditioned of trace / largest diagonal, so the axis stays accurate near pi
  // where the skew part of R vanishes, and the vector part stays accurate near 0.
  Eigen::Quaterniond q(rotation);
  q.normalize();
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();  // principal branch: angle in [0, pi]
  const Eigen::Vector3d v = q.vec();
  const double sin_half = v.norm();
  const double cos_half = q.w();
  if (sin_half < 1e-8) {
    // angle = 2 atan(s / c); 2 atan(s/c)/s = (2/c)(1 - s^2/(3 c^2) + ...), c ~ 1 here.
    return (2.0 / cos_half) * (1.0 - sin_half * sin_half / (3.0 * cos_half * cos_half)) * v;
  }
  const double angle = 2.0 * std::atan2(sin_half, cos_half);
  return (angle / sin_half) * v;
}

Eigen::Matrix3d right_jacobian(const Eigen::Vector3d& rotation_vector) {
  const double angle = rotation_vector.norm();
  const Eigen::Matrix3d r_hat = hat(rotation_vector);
  return Eigen::Matrix3d::Identity() - one_minus_cos_over_angle_squared(angle) * r_hat +
         angle_minus_sin_over_angle_cubed(angle) * r_hat * r_hat;
}

Eigen::Matrix3d right_jacobian_inverse(const Eigen::Vector3d& rotation_vector) {
  const double angle = rotation_vector.norm();
  const Eigen::Matrix3d r_hat = hat(rotation_vector);
  return Eigen::Matrix3d::Identity() + 0.5 * r_hat +
         inverse_jacobian_coefficient(angle) * r_hat * r_hat;
}

Eigen::Matrix3d left_jacobian(const Eigen::Vector3d& rotation_vector) {
  return right_jacobian(-rotation_vector);
}

Eigen::Matrix3d left_jacobian_inverse(const Eigen::Vector3d& rotation_vector) {
  return right_jacobian_inverse(-rotation_vector);
}

Eigen::Matrix3d exp_times_point_jacobian(const Eigen::Vector3d& rotation_vector,
                                         const Eigen::Vector3d& point) {
  // exp(r + d) p ~= exp(r) exp(J_r d) p ~= exp(r) (p + (J_r d) x p)
  //             = exp(r) p - exp(r) hat(p) J_r d.
  return -exp(rotation_vector) * hat(point) * right_jacobian(rotation_vector);
}

}  // namespace ekfslam::so3
