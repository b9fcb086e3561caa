#pragma once
// Unicycle velocity motion model (MRCLAM odometry): forward speed v and turn rate
// omega held constant over dt, integrated exactly along the circular arc.
//
//   alpha = omega dt
//   x' = x + v dt (cos(theta) A(alpha) - sin(theta) B(alpha))
//   y' = y + v dt (sin(theta) A(alpha) + cos(theta) B(alpha))
//   theta' = wrap(theta + alpha)
// with A = sin(alpha)/alpha, B = (1 - cos(alpha))/alpha. This is the familiar
// (v/omega)(sin(theta + alpha) - sin(theta), ...) form rewritten so that omega -> 0
// has no 0/0: A -> 1, B -> 0 gives the straight line x' = x + v dt cos(theta). Below
// |alpha| = 0.5 A, B and their derivatives are evaluated by Taylor series, which
// agree with the closed forms to ~1e-16 at the switch, so the model and its
// Jacobians are continuous in omega.

#include <Eigen/Core>

namespace ekfslam::models {

/// Pose (x, y, theta) after driving `control` = (v [m/s], omega [rad/s]) for dt >= 0
/// seconds, heading wrapped to (-pi, pi]. Optional Jacobians with respect to the pose
/// and the control. Throws std::invalid_argument for negative or non-finite dt or
/// non-finite pose/control.
Eigen::Vector3d unicycle_predict(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                 double dt, Eigen::Matrix3d* J_pose = nullptr,
                                 Eigen::Matrix<double, 3, 2>* J_control = nullptr);

}  // namespace ekfslam::models
