#include "ekfslam/models/ackermann_car.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::models {
namespace {

void require_valid_geometry(const AckermannCarGeometry& g, const char* caller) {
  if (!(g.wheelbase > 0.0) || !std::isfinite(g.wheelbase) ||
      !std::isfinite(g.encoder_lateral_offset) || !std::isfinite(g.laser_ahead_of_front_axle) ||
      !std::isfinite(g.laser_left_offset)) {
    throw std::invalid_argument(std::string(caller) +
                                ": geometry must be finite with a positive wheelbase");
  }
}

/// The encoder speed ratio 1 - tan(steer) H / L, validated.
double encoder_speed_ratio(double steering, const AckermannCarGeometry& g, const char* caller) {
  if (!std::isfinite(steering) || !(std::abs(steering) < kMaxAckermannSteering)) {
    throw std::invalid_argument(std::string(caller) +
                                ": steering must be finite and below kMaxAckermannSteering");
  }
  const double ratio = 1.0 - std::tan(steering) * g.encoder_lateral_offset / g.wheelbase;
  if (!(ratio > kMinEncoderSpeedRatio)) {
    throw std::invalid_argument(std::string(caller) +
                                ": the encoder wheel is at or beyond the centre of rotation");
  }
  return ratio;
}

}  // namespace

double ackermann_axle_speed(double encoder_speed, double steering,
                            const AckermannCarGeometry& geometry, double* d_encoder_speed,
                            double* d_steering) {
  require_valid_geometry(geometry, "ackermann_axle_speed");
  if (!std::isfinite(encoder_speed)) {
    throw std::invalid_argument("ackermann_axle_speed: encoder speed must be finite");
  }
  const double ratio = encoder_speed_ratio(steering, geometry, "ackermann_axle_speed");
  const double c = std::cos(steering);
  const double sec2 = 1.0 / (c * c);
  if (d_encoder_speed) *d_encoder_speed = 1.0 / ratio;
  // d ratio / d steer = -sec^2(steer) H / L.
  if (d_steering) {
    *d_steering = encoder_speed * sec2 * geometry.encoder_lateral_offset /
                  (geometry.wheelbase * ratio * ratio);
  }
  return encoder_speed / ratio;
}

Eigen::Vector3d ackermann_predict(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                  double dt, const AckermannCarGeometry& geometry,
                                  Eigen::Matrix3d* J_pose, Eigen::Matrix<double, 3, 2>* J_control) {
  if (!(dt >= 0.0) || !std::isfinite(dt)) {
    throw std::invalid_argument("ackermann_predict: dt must be non-negative and finite");
  }
  if (!pose.allFinite() || !control.allFinite()) {
    throw std::invalid_argument("ackermann_predict: pose and control must be finite");
  }
  require_valid_geometry(geometry, "ackermann_predict");
  const double steering = control(1);
  double dv_dve = 0.0;
  double dv_dsteer = 0.0;
  const double v = ackermann_axle_speed(control(0), steering, geometry, &dv_dve, &dv_dsteer);
  const double L = geometry.wheelbase;
  const double A = geometry.laser_forward_offset();
  const double b = geometry.laser_left_offset;
  const double tan_steer = std::tan(steering);
  const double cos_steer = std::cos(steering);
  const double sec2 = 1.0 / (cos_steer * cos_steer);
  // Yaw rate w = v tan(steer) / L and its derivatives.
  const double w = v * tan_steer / L;
  const double dw_dve = dv_dve * tan_steer / L;
  const double dw_dsteer = (dv_dsteer * tan_steer + v * sec2) / L;

  const double phi = pose(2);
  const double c = std::cos(phi);
  const double s = std::sin(phi);
  // Lever arm of the laser about the rear axle centre, rotated into the world:
  // r = Rot(phi) (A, b); w x r = w (-r_y, r_x).
  const double r_x = A * c - b * s;
  const double r_y = A * s + b * c;
  const double vx = v * c - w * r_y;
  const double vy = v * s + w * r_x;

  if (J_pose) {
    // d vx / d phi = -v s - w r_x = -vy;  d vy / d phi = v c - w r_y = vx.
    *J_pose << 1.0, 0.0, -dt * vy,  //
        0.0, 1.0, dt * vx,          //
        0.0, 0.0, 1.0;
  }
  if (J_control) {
    *J_control << dt * (c * dv_dve - r_y * dw_dve), dt * (c * dv_dsteer - r_y * dw_dsteer),  //
        dt * (s * dv_dve + r_x * dw_dve), dt * (s * dv_dsteer + r_x * dw_dsteer),            //
        dt * dw_dve, dt * dw_dsteer;
  }
  return Eigen::Vector3d(pose(0) + dt * vx, pose(1) + dt * vy, wrap_angle(phi + dt * w));
}

Eigen::Matrix3d ackermann_control_noise(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                        double dt, const Eigen::Matrix2d& control_covariance,
                                        const AckermannCarGeometry& geometry) {
  if (!control_covariance.allFinite() || control_covariance(0, 1) != control_covariance(1, 0) ||
      control_covariance(0, 0) < 0.0 || control_covariance(1, 1) < 0.0) {
    throw std::invalid_argument(
        "ackermann_control_noise: control covariance must be finite and symmetric with "
        "non-negative variances");
  }
  Eigen::Matrix<double, 3, 2> J_control;
  ackermann_predict(pose, control, dt, geometry, nullptr, &J_control);
  const Eigen::Matrix3d Q = J_control * control_covariance * J_control.transpose();
  return 0.5 * (Q + Q.transpose());  // exactly symmetric
}

Eigen::Matrix3d ackermann_control_noise(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                        double dt, double sigma_speed, double sigma_steering,
                                        const AckermannCarGeometry& geometry) {
  if (!std::isfinite(sigma_speed) || !std::isfinite(sigma_steering) || sigma_speed < 0.0 ||
      sigma_steering < 0.0) {
    throw std::invalid_argument("ackermann_control_noise: sigmas must be non-negative and finite");
  }
  const Eigen::Matrix2d covariance =
      Eigen::Vector2d(sigma_speed * sigma_speed, sigma_steering * sigma_steering).asDiagonal();
  return ackermann_control_noise(pose, control, dt, covariance, geometry);
}

Eigen::Vector2d ackermann_rear_axle_position(const Eigen::Vector3d& pose,
                                             const AckermannCarGeometry& geometry) {
  const double A = geometry.laser_forward_offset();
  const double b = geometry.laser_left_offset;
  const double c = std::cos(pose(2));
  const double s = std::sin(pose(2));
  return Eigen::Vector2d(pose(0) - (A * c - b * s), pose(1) - (A * s + b * c));
}

}  // namespace ekfslam::models
