#pragma once
// Ackermann car model of the Victoria Park utility car (J. Guivant, E. Nebot,
// "Optimization of the simultaneous localization and map-building algorithm for
// real-time implementation", IEEE Trans. Robotics and Automation 17(3), 2001; the
// same equations as the Victoria Park EKF-SLAM benchmark code).
//
// Geometry (original_mat/info.txt and its drawing car.bmp, car seen from above):
//   L = 2.83 m  wheelbase, rear axle to front axle;
//   H = 0.76 m  lateral distance from the car's centre line to the rear LEFT wheel,
//               where the speed encoder is;
//   a = 0.95 m  how far the laser is ahead of the FRONT axle (the drawing puts a
//               between the laser and the front axle, L between the axles), so the
//               laser is L + a = 3.78 m ahead of the rear axle -- the 3.78 the
//               benchmark code uses as "a";
//   b = 0.5 m   how far the laser is left of the centre line (the drawing puts it on
//               the encoder's side).
// The laser and the GPS antenna share that position.
//
// THE POSE (x, y, phi) IS THE LASER POSITION, with phi the heading of the car's
// longitudinal axis (as in the original formulation): range-bearing observations are
// taken from the pose itself with no mount offset, and GPS fixes compare with it
// directly. The centre of the rear axle is at (x, y) - Rot(phi) (L + a, b).
//
// Controls u = (v_e, steer): the encoder speed at the rear left wheel [m/s] and the
// front steering angle [rad], positive = turning left. With the rear axle centre
// turning about the centre of rotation at lateral distance R = L / tan(steer), the
// left wheel (at R - H from it) runs at v_e = v_c (1 - tan(steer) H / L), hence
//   v_c = v_e / (1 - tan(steer) H / L),   yaw rate w = v_c tan(steer) / L,
// and the laser point (A, b) = (L + a, b) in the rear-axle frame moves at
// v_c heading + w x r. One Euler step of dt:
//   x   += dt (v_c cos(phi) - w (A sin(phi) + b cos(phi)))
//   y   += dt (v_c sin(phi) + w (A cos(phi) - b sin(phi)))
//   phi += dt w
// (the brief's/benchmark's formula with a -> A = L + a).

#include <Eigen/Core>

namespace ekfslam::models {

struct AckermannCarGeometry {
  double wheelbase = 2.83;               ///< L [m]
  double encoder_lateral_offset = 0.76;  ///< H [m], centre line to the rear left wheel
  double laser_ahead_of_front_axle = 0.95;  ///< a [m] of info.txt
  double laser_left_offset = 0.5;        ///< b [m], left of the centre line

  /// The laser's distance ahead of the rear axle, L + a (the "a" of the equations).
  double laser_forward_offset() const { return wheelbase + laser_ahead_of_front_axle; }
};

/// |steer| must stay below this (about 69 degrees; the Victoria Park car never
/// exceeds 0.6 rad). Beyond it tan(steer) explodes and, for the default geometry, the
/// encoder wheel nears the centre of rotation (1 - tan(steer) H / L -> 0).
inline constexpr double kMaxAckermannSteering = 1.2;
/// 1 - tan(steer) H / L must exceed this: the encoder wheel is not at (or beyond) the
/// centre of rotation, where its speed says nothing about the car's.
inline constexpr double kMinEncoderSpeedRatio = 0.1;

/// Speed of the rear axle centre, v_e / (1 - tan(steer) H / L), with optional
/// derivatives wrt v_e and steer. Throws std::invalid_argument as ackermann_predict.
double ackermann_axle_speed(double encoder_speed, double steering,
                            const AckermannCarGeometry& geometry = {},
                            double* d_encoder_speed = nullptr, double* d_steering = nullptr);

/// Pose (laser x, y, heading phi) after one Euler step of dt >= 0 seconds with
/// `control` = (v_e [m/s], steer [rad]); heading wrapped to (-pi, pi]. Optional
/// Jacobians wrt the pose and the control. Throws std::invalid_argument for negative
/// or non-finite dt, non-finite pose or control, |steer| >= kMaxAckermannSteering, an
/// encoder speed ratio at or below kMinEncoderSpeedRatio, or a non-positive wheelbase.
Eigen::Vector3d ackermann_predict(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                  double dt, const AckermannCarGeometry& geometry = {},
                                  Eigen::Matrix3d* J_pose = nullptr,
                                  Eigen::Matrix<double, 3, 2>* J_control = nullptr);

/// Pose-space process noise of one step from noisy controls: J_u Sigma_u J_u^T with
/// J_u the control Jacobian at (pose, control, dt) and Sigma_u the 2x2 covariance of
/// (v_e, steer), e.g. diag(sigma_v^2, sigma_steer^2). Throws std::invalid_argument
/// for a non-finite or non-symmetric covariance or a negative variance, and as
/// ackermann_predict.
Eigen::Matrix3d ackermann_control_noise(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                        double dt, const Eigen::Matrix2d& control_covariance,
                                        const AckermannCarGeometry& geometry = {});

/// Convenience: diag(sigma_speed^2, sigma_steering^2) as the control covariance.
Eigen::Matrix3d ackermann_control_noise(const Eigen::Vector3d& pose, const Eigen::Vector2d& control,
                                        double dt, double sigma_speed, double sigma_steering,
                                        const AckermannCarGeometry& geometry = {});

/// Position of the rear axle centre for a (laser) pose: (x, y) - Rot(phi) (L + a, b).
Eigen::Vector2d ackermann_rear_axle_position(const Eigen::Vector3d& pose,
                                             const AckermannCarGeometry& geometry = {});

}  // namespace ekfslam::models
