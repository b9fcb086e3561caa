#pragma once
// Angle helpers. Radians everywhere inside the library; degrees only at the edges.

#include <cmath>
#include <numbers>

namespace ekfslam {

/// Wraps an angle to (-pi, pi]. Works for any finite input, not just one turn away.
inline double wrap_angle(double angle) {
  constexpr double kPi = std::numbers::pi;
  // Fast path (most calls): the formula below returns an angle in (-pi, pi] unchanged,
  // bit for bit: std::remainder(x, 2 pi) is x for |x| < pi, and for x = pi (a tie, the
  // even quotient 0 wins); -0 stays -0. -pi itself becomes +pi below, and NaN fails both
  // comparisons, so neither takes this path.
  if (angle > -kPi && angle <= kPi) return angle;
  constexpr double kTwoPi = 2.0 * kPi;
  double wrapped = std::remainder(angle, kTwoPi);  // in [-pi, pi]
  if (wrapped <= -kPi) wrapped += kTwoPi;
  return wrapped;
}

constexpr double deg_to_rad(double degrees) { return degrees * std::numbers::pi / 180.0; }
constexpr double rad_to_deg(double radians) { return radians * 180.0 / std::numbers::pi; }

}  // namespace ekfslam
