#include "ekfslam/pipelines/swing/swing_angle.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "ekfslam/models/swing_rate.hpp"

namespace ekfslam::pipelines::swing {

double wrap_angle(double angle_rad) {
  double wrapped = std::remainder(angle_rad, 2.0 * std::numbers::pi);  // [-pi, pi]
  if (wrapped <= -std::numbers::pi) wrapped += 2.0 * std::numbers::pi;
  return wrapped;
}

SwingAngle swing_angle(const Eigen::Vector3d& camera, const Eigen::Vector3d& reference,
                       const Eigen::Vector3d& centre, double inclination, double azimuth,
                       const Eigen::Matrix<double, 11, 11>* covariance,
                       Eigen::Matrix<double, 1, 11>* jacobian) {
  if (!camera.allFinite() || !reference.allFinite() || !centre.allFinite() ||
      !std::isfinite(inclination) || !std::isfinite(azimuth)) {
    throw std::invalid_argument("swing_angle: non-finite input");
  }
  if (covariance != nullptr && !covariance->allFinite()) {
    throw std::invalid_argument("swing_angle: non-finite covariance");
  }
  Eigen::Matrix<double, 3, 2> direction_jacobian;
  const Eigen::Vector3d a = models::swing_axis_direction(inclination, azimuth, &direction_jacobian);
  const Eigen::Vector3d v = camera - centre;
  const Eigen::Vector3d w = reference - centre;
  const double av = a.dot(v);
  const double aw = a.dot(w);
  const Eigen::Vector3d v_perp = v - av * a;
  const Eigen::Vector3d w_perp = w - aw * a;

  SwingAngle result;
  if (jacobian != nullptr) jacobian->setZero();
  // On the axis the projection is a point and the angle is undefined; 1e-9 relative to
  // the lever (or 1 nm) is far below any real camera or landmark offset.
  if (v_perp.norm() <= 1e-9 * std::max(1.0, v.norm()) ||
      w_perp.norm() <= 1e-9 * std::max(1.0, w.norm())) {
    result.degenerate = true;
    result.std_rad = std::numeric_limits<double>::infinity();
    return result;
  }
  const Eigen::Vector3d w_cross_v = w.cross(v);
  const double sine_part = a.dot(w_cross_v);      // |v_perp||w_perp| sin(theta)
  const double cosine_part = w.dot(v) - aw * av;  // |v_perp||w_perp| cos(theta)
  result.angle_rad = wrap_angle(std::atan2(sine_part, cosine_part));

  if (jacobian == nullptr && covariance == nullptr) return result;
  const double denominator = sine_part * sine_part + cosine_part * cosine_part;
  const Eigen::Vector3d dS_dv = a.cross(w);
  const Eigen::Vector3d dS_dw = v.cross(a);
  const Eigen::Vector3d dS_da = w_cross_v;
  const Eigen::Vector3d dC_dv = w - aw * a;
  const Eigen::Vector3d dC_dw = v - av * a;
  const Eigen::Vector3d dC_da = -av * w - aw * v;
  const Eigen::Vector3d d_dv = (cosine_part * dS_dv - sine_part * dC_dv) / denominator;
  const Eigen::Vector3d d_dw = (cosine_part * dS_dw - sine_part * dC_dw) / denominator;
  const Eigen::Vector3d d_da = (cosine_part * dS_da - sine_part * dC_da) / denominator;
  Eigen::Matrix<double, 1, 11> full;
  full.segment<3>(0) = d_dv.transpose();
  full.segment<3>(3) = d_dw.transpose();
  full.segment<3>(6) = -(d_dv + d_dw).transpose();
  full.segment<2>(9) = d_da.transpose() * direction_jacobian;
  if (jacobian != nullptr) *jacobian = full;
  if (covariance != nullptr) {
    const double variance = (full * (*covariance) * full.transpose())(0, 0);
    result.std_rad = std::sqrt(std::max(0.0, variance));
  }
  return result;
}

double CumulativeSwingAngle::update(double wrapped_angle_rad) {
  if (!std::isfinite(wrapped_angle_rad)) {
    throw std::invalid_argument("CumulativeSwingAngle::update: non-finite angle");
  }
  const double wrapped = wrap_angle(wrapped_angle_rad);
  if (!initialised_) {
    initialised_ = true;
    value_ = wrapped;
  } else {
    value_ += wrap_angle(wrapped - last_wrapped_);
  }
  last_wrapped_ = wrapped;
  revolutions_ = static_cast<int>(std::lround((value_ - wrapped) / (2.0 * std::numbers::pi)));
  return value_;
}

void CumulativeSwingAngle::reset() { *this = CumulativeSwingAngle{}; }

}  // namespace ekfslam::pipelines::swing
