#pragma once
// Differential-drive arc model of the KOALA robot, section 8.2, eqs. (8.1)-(8.7).
//
// Control: the arc the geometric centre drives, u = (s, theta): arc length s (8.1)
// and rotation theta, from the wheel encoders by (8.2), (8.3). The robot moves on a
// circular arc of radius r = s / theta; it ends at the end of the chord AC:
//   x' = x + D cos(psi),  y' = y + D sin(psi),  phi' = phi + theta        (8.4, 8.5)
// with D = |AC| and psi the chord's heading.
//
// Chord length D (ChordLength):
//   kSmallRotationRule  as printed: D = 2 r sin(theta/2) = 2 (s/theta) sin(theta/2), but
//                       D = s when |theta| < small_rotation_threshold (5 degrees), the
//                       paper's fix for r -> infinity. This makes the model jump at the
//                       threshold: the chord shrinks by s (1 - sinc(t/2)) with t the
//                       threshold, 3.173e-4 s at 5 degrees (0.32 mm per metre driven).
//   kExact (default)    D = s sinc(theta/2) for every theta, by series near 0: the same
//                       as the paper's formula at and above the threshold, continuous and
//                       differentiable everywhere, and more accurate below it (by up to
//                       s theta^2 / 24). Default because an EKF wants a smooth model whose
//                       Jacobian is the derivative of what it predicts.
//
// Chord heading psi (ChordHeading):
//   kInitialHeading     as printed in (8.4), (8.5) and (8.7): psi = phi.
//   kMidArc (default)   psi = phi + theta/2, where the chord of a circular arc leaving at
//                       heading phi actually points (tangent-chord angle theta/2). The
//                       printed psi = phi puts the robot off its arc sideways by
//                       D sin(theta/2), 4.4% of D at 5 degrees; it is exact only for pure
//                       translation (theta = 0) or pure rotation (s = 0), which is the
//                       paper's operating assumption ("never subjected to simultaneous
//                       commands of rotational and translational motion"). Under that
//                       assumption both headings give identical results.
//   DiffDriveArcModel::as_printed() selects both printed forms.
//
// Jacobians are those of the function actually computed, with respect to the pose
// and (s, theta). For the printed model below the threshold, d/d(s, theta) reduces
// to eq. (8.6) and d/dpose to eq. (8.7). (Eq. (8.6) also drops dD/dtheta above the
// threshold; we do not, since D = 2 (s/theta) sin(theta/2) depends on theta there.)
//
// Noise (8.7, Q): independent errors proportional to the motion,
//   sigma_s = |s| * std_per_unit_distance,  sigma_theta = |theta| * std_per_unit_rotation.
// The paper writes sigma_D for the displacement; we attach it to s, the quantity the
// encoders measure (equal to D under the small-rotation rule).

#include <Eigen/Core>

#include "ekfslam/core/angles.hpp"

namespace ekfslam::models {

/// Wheel geometry for eqs. (8.2), (8.3): K2 = wheel_radius, K1 = wheel_radius / wheel_base
/// for wheel rotations in radians.
struct WheelGeometry {
  double wheel_radius = 0.0;  ///< m
  double wheel_base = 0.0;    ///< m, distance between the left and right wheel contacts
};

/// (s, theta) from the left and right wheel rotations (rad, positive forwards):
///   theta = K1 (right - left)  (8.2),   s = (K2 / 2) (right + left)  (8.3),
/// theta positive counter-clockwise. Optional constant 2x2 Jacobian with respect to
/// (left, right). Throws std::invalid_argument for a non-positive radius or base or
/// non-finite input.
Eigen::Vector2d arc_from_wheel_rotations(double left_rotation, double right_rotation,
                                         const WheelGeometry& geometry,
                                         Eigen::Matrix2d* J_wheels = nullptr);

enum class ChordLength { kSmallRotationRule, kExact };
enum class ChordHeading { kInitialHeading, kMidArc };

struct DiffDriveArcModel {
  ChordLength chord_length = ChordLength::kExact;
  ChordHeading chord_heading = ChordHeading::kMidArc;
  /// The paper's switch to D = s (radians); used by kSmallRotationRule only.
  double small_rotation_threshold = deg_to_rad(5.0);

  /// Eqs. (8.4), (8.5) exactly as printed: small-rotation rule at 5 degrees and the
  /// chord along the initial heading.
  static DiffDriveArcModel as_printed();

  /// Chord length D(s, theta) with its optional 1x2 gradient d D / d(s, theta).
  /// Throws std::invalid_argument for a negative or non-finite threshold or non-finite input.
  double chord(double s, double theta, Eigen::RowVector2d* J_arc = nullptr) const;

  /// How much the printed chord drops when |theta| crosses the threshold for an arc of
  /// length s: s (1 - sinc(threshold / 2)).
  double chord_jump_at_threshold(double s) const;

  /// Pose (x, y, phi) after driving `arc` = (s, theta) from `pose`, heading wrapped to
  /// (-pi, pi], with optional Jacobians with respect to the pose and the arc.
  /// Throws std::invalid_argument for non-finite input or a bad threshold.
  Eigen::Vector3d predict(const Eigen::Vector3d& pose, const Eigen::Vector2d& arc,
                          Eigen::Matrix3d* J_pose = nullptr,
                          Eigen::Matrix<double, 3, 2>* J_arc = nullptr) const;
};

/// Motion-proportional control noise of section 8.2.
struct DiffDriveNoise {
  double std_per_unit_distance = 0.0;  ///< sigma_s / |s| (m per m driven)
  double std_per_unit_rotation = 0.0;  ///< sigma_theta / |theta| (rad per rad turned)

  /// Covariance of (s, theta): diag((|s| k_s)^2, (|theta| k_theta)^2); zero for no motion.
  /// Throws std::invalid_argument for negative or non-finite factors or input.
  Eigen::Matrix2d covariance(const Eigen::Vector2d& arc) const;
};

}  // namespace ekfslam::models
