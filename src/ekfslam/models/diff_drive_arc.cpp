#include "ekfslam/models/diff_drive_arc.hpp"

#include <cmath>
#include <stdexcept>

namespace ekfslam::models {
namespace {

// sinc(x) = sin(x)/x and its derivative, by Taylor series for |x| < 0.25 (ten terms,
// the first dropped one below 1e-30) where the closed forms lose precision or divide
// by zero; the two forms agree to ~1e-16 at the switch.
struct Sinc {
  double value = 1.0;
  double derivative = 0.0;
};

Sinc sinc(double x) {
  Sinc out;
  if (std::abs(x) < 0.25) {
    // sinc = sum (-1)^n x^(2n) / (2n+1)!,  sinc' = sum (-1)^n 2n x^(2n-1) / (2n+1)!
    out = Sinc{0.0, 0.0};
    double power = 1.0;           // x^(2n)
    double previous_power = 0.0;  // x^(2n-2)
    double factorial = 1.0;       // (2n+1)!
    double sign = 1.0;
    for (int n = 0; n < 10; ++n) {
      const double two_n = 2.0 * n;
      out.value += sign * power / factorial;
      out.derivative += sign * two_n * previous_power * x / factorial;
      previous_power = power;
      power *= x * x;
      factorial *= (two_n + 2.0) * (two_n + 3.0);
      sign = -sign;
    }
    return out;
  }
  out.value = std::sin(x) / x;
  out.derivative = (x * std::cos(x) - std::sin(x)) / (x * x);
  return out;
}

void require_valid_threshold(double threshold) {
  if (!(threshold >= 0.0) || !std::isfinite(threshold)) {
    throw std::invalid_argument(
        "DiffDriveArcModel: small_rotation_threshold must be non-negative and finite");
  }
}

}  // namespace

Eigen::Vector2d arc_from_wheel_rotations(double left_rotation, double right_rotation,
                                         const WheelGeometry& geometry, Eigen::Matrix2d* J_wheels) {
  if (!(geometry.wheel_radius > 0.0) || !(geometry.wheel_base > 0.0) ||
      !std::isfinite(geometry.wheel_radius) || !std::isfinite(geometry.wheel_base)) {
    throw std::invalid_argument(
        "arc_from_wheel_rotations: wheel radius and wheel base must be positive and finite");
  }
  if (!std::isfinite(left_rotation) || !std::isfinite(right_rotation)) {
    throw std::invalid_argument("arc_from_wheel_rotations: wheel rotations must be finite");
  }
  const double k1 = geometry.wheel_radius / geometry.wheel_base;  // (8.2)
  const double k2 = geometry.wheel_radius;                        // (8.3)
  if (J_wheels) {
    *J_wheels << 0.5 * k2, 0.5 * k2,  //
        -k1, k1;
  }
  return Eigen::Vector2d(0.5 * k2 * (right_rotation + left_rotation),
                         k1 * (right_rotation - left_rotation));
}

DiffDriveArcModel DiffDriveArcModel::as_printed() {
  DiffDriveArcModel model;
  model.chord_length = ChordLength::kSmallRotationRule;
  model.chord_heading = ChordHeading::kInitialHeading;
  model.small_rotation_threshold = deg_to_rad(5.0);
  return model;
}

double DiffDriveArcModel::chord(double s, double theta, Eigen::RowVector2d* J_arc) const {
  require_valid_threshold(small_rotation_threshold);
  if (!std::isfinite(s) || !std::isfinite(theta)) {
    throw std::invalid_argument("DiffDriveArcModel::chord: arc must be finite");
  }
  if (chord_length == ChordLength::kSmallRotationRule &&
      std::abs(theta) < small_rotation_threshold) {
    if (J_arc) *J_arc << 1.0, 0.0;  // AC = s
    return s;
  }
  // 2 r sin(theta/2) with r = s / theta, i.e. s sinc(theta/2).
  const Sinc k = sinc(0.5 * theta);
  if (J_arc) *J_arc << k.value, 0.5 * s * k.derivative;
  return s * k.value;
}

double DiffDriveArcModel::chord_jump_at_threshold(double s) const {
  require_valid_threshold(small_rotation_threshold);
  return s * (1.0 - sinc(0.5 * small_rotation_threshold).value);
}

Eigen::Vector3d DiffDriveArcModel::predict(const Eigen::Vector3d& pose, const Eigen::Vector2d& arc,
                                           Eigen::Matrix3d* J_pose,
                                           Eigen::Matrix<double, 3, 2>* J_arc) const {
  if (!pose.allFinite() || !arc.allFinite()) {
    throw std::invalid_argument("DiffDriveArcModel::predict: pose and arc must be finite");
  }
  const double s = arc(0);
  const double theta = arc(1);
  Eigen::RowVector2d J_chord;
  const double D = chord(s, theta, &J_chord);
  const double heading_gain =
      chord_heading == ChordHeading::kMidArc ? 0.5 : 0.0;  // d psi / d theta
  const double psi = pose(2) + heading_gain * theta;
  const double c = std::cos(psi);
  const double sn = std::sin(psi);
  if (J_pose) {
    // Eq. (8.7) with psi for phi.
    *J_pose << 1.0, 0.0, -D * sn,  //
        0.0, 1.0, D * c,           //
        0.0, 0.0, 1.0;
  }
  if (J_arc) {
    *J_arc << J_chord(0) * c, J_chord(1) * c - heading_gain * D * sn,  //
        J_chord(0) * sn, J_chord(1) * sn + heading_gain * D * c,       //
        0.0, 1.0;
  }
  return Eigen::Vector3d(pose(0) + D * c, pose(1) + D * sn, wrap_angle(pose(2) + theta));
}

Eigen::Matrix2d DiffDriveNoise::covariance(const Eigen::Vector2d& arc) const {
  if (!(std_per_unit_distance >= 0.0) || !(std_per_unit_rotation >= 0.0) ||
      !std::isfinite(std_per_unit_distance) || !std::isfinite(std_per_unit_rotation)) {
    throw std::invalid_argument(
        "DiffDriveNoise: standard deviations per unit motion must be non-negative and finite");
  }
  if (!arc.allFinite()) throw std::invalid_argument("DiffDriveNoise: arc must be finite");
  const double sigma_s = std::abs(arc(0)) * std_per_unit_distance;
  const double sigma_theta = std::abs(arc(1)) * std_per_unit_rotation;
  return Eigen::Vector2d(sigma_s * sigma_s, sigma_theta * sigma_theta).asDiagonal();
}

}  // namespace ekfslam::models
