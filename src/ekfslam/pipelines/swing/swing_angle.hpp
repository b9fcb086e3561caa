#pragma once
// Swing angle from the filter's estimates, the swing-angle paper's III-G: with
// v = o_c - o_r (camera) and w = o_l1 - o_r (reference landmark), both projected on the
// plane normal to the unit axis a = models::swing_axis_direction(inclination, azimuth),
//   v_perp = v - (a.v) a,   w_perp = w - (a.w) a,
// the swing angle is the signed angle from w_perp to v_perp, right-handed about a:
//   theta = atan2(a . (w_perp x v_perp), w_perp . v_perp) = atan2(a . (w x v), w.v - (a.w)(a.v)),
// in (-pi, pi]. Its Jacobian (1x11) with respect to [camera, reference, centre,
// inclination, azimuth] is analytic: with S = a.(w x v), C = w.v - (a.w)(a.v),
//   dtheta = (C dS - S dC) / (S^2 + C^2),
//   dS = (a x w).dv + (v x a).dw + (w x v).da,
//   dC = (w - (a.w) a).dv + (v - (a.v) a).dw - ((a.v) w + (a.w) v).da,
// dv = d camera - d centre, dw = d reference - d centre, da = A d(inclination, azimuth)
// with A the 3x2 Jacobian of swing_axis_direction. S^2 + C^2 = |v_perp|^2 |w_perp|^2, so
// the angle and its
// Jacobian are undefined when the camera or the reference lies on the axis (v_perp or
// w_perp zero): swing_angle then returns angle 0 and an infinite std (and a zero Jacobian),
// the caller must not use it. In practice the camera is metres from the axis.

#include <Eigen/Core>

namespace ekfslam::pipelines::swing {

struct SwingAngle {
  double angle_rad = 0.0;   ///< in (-pi, pi]
  double std_rad = 0.0;     ///< from the input covariance; 0 without; +inf when degenerate
  bool degenerate = false;  ///< camera or reference (numerically) on the axis
};

/// The swing angle and its standard deviation from the 11x11 covariance of
/// [camera(3), reference(3), centre(3), inclination, azimuth] (if given), with the optional
/// 1x11 Jacobian. Throws std::invalid_argument for non-finite input.
SwingAngle swing_angle(const Eigen::Vector3d& camera, const Eigen::Vector3d& reference,
                       const Eigen::Vector3d& centre, double inclination, double azimuth,
                       const Eigen::Matrix<double, 11, 11>* covariance = nullptr,
                       Eigen::Matrix<double, 1, 11>* jacobian = nullptr);

/// Wraps an angle into (-pi, pi].
double wrap_angle(double angle_rad);

/// Cumulative signed swing angle: whole revolutions counted from successive wrapped angles,
/// assuming the true change between updates is below pi in magnitude (the step is taken as
/// the wrapped difference). The first update sets the value to its angle (0 revolutions).
class CumulativeSwingAngle {
 public:
  /// Feeds the next wrapped angle (any value; it is wrapped) and returns the cumulative
  /// angle (rad). Throws std::invalid_argument for a non-finite angle.
  double update(double wrapped_angle_rad);
  double value() const { return value_; }
  /// Whole turns: the cumulative angle is wrapped + 2 pi revolutions().
  int revolutions() const { return revolutions_; }
  bool initialised() const { return initialised_; }
  void reset();

 private:
  bool initialised_ = false;
  double last_wrapped_ = 0.0;
  double value_ = 0.0;
  int revolutions_ = 0;
};

}  // namespace ekfslam::pipelines::swing
