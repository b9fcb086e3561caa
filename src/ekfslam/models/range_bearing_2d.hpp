#pragma once
// 2D range-bearing observation of a point landmark from a planar pose, e.g. the
// MRCLAM camera or the Victoria Park laser (which sits ahead of the rear axle, hence
// the mount offset).
//
// Frames: pose = (x, y, theta) of the body in the world; mount = (x_s, y_s, theta_s)
// of the sensor in the body frame. The sensor sits at
//   s = (x, y) + Rot(theta) (x_s, y_s),   heading theta + theta_s,
// and measures z = (|l - s|, wrap(atan2(l_y - s_y, l_x - s_x) - theta - theta_s)).

#include <Eigen/Core>

namespace ekfslam::models {

struct RangeBearingSensor {
  /// Ranges at or below this (metres) are rejected: the bearing is undefined and the
  /// Jacobians (~1/range, 1/range^2) meaningless.
  static constexpr double kMinimumRange = 1e-9;

  Eigen::Vector3d mount = Eigen::Vector3d::Zero();  // sensor pose in the body frame

  /// (range, bearing) of `landmark` seen from `pose`, bearing wrapped to (-pi, pi].
  /// Optional Jacobians of (range, bearing) with respect to the pose and the landmark.
  /// Throws std::invalid_argument if the landmark is within kMinimumRange of the sensor
  /// or an input is not finite.
  Eigen::Vector2d observe(const Eigen::Vector3d& pose, const Eigen::Vector2d& landmark,
                          Eigen::Matrix<double, 2, 3>* J_pose = nullptr,
                          Eigen::Matrix2d* J_landmark = nullptr) const;

  /// The landmark that produces measurement z = (range, bearing) from `pose`, with
  /// optional Jacobians with respect to the pose and z (for augmenting the filter).
  /// Throws std::invalid_argument if the range is not above kMinimumRange or an input
  /// is not finite.
  Eigen::Vector2d inverse(const Eigen::Vector3d& pose, const Eigen::Vector2d& z,
                          Eigen::Matrix<double, 2, 3>* J_pose = nullptr,
                          Eigen::Matrix2d* J_z = nullptr) const;

  /// z - z_predicted with the bearing difference wrapped to (-pi, pi].
  static Eigen::Vector2d residual(const Eigen::Vector2d& z, const Eigen::Vector2d& z_predicted);

  /// Sensor pose (x, y, heading) in the world for a body pose, heading not wrapped,
  /// with its optional Jacobian with respect to the body pose.
  Eigen::Vector3d sensor_pose(const Eigen::Vector3d& pose, Eigen::Matrix3d* J_pose = nullptr) const;
};

}  // namespace ekfslam::models
