#pragma once
// Angle helpers. Radians everywhere inside the library; degrees only at the edges.

#include <cmath>
#include <numbers>

namespace ekfslam {

/// Wraps an angle to (-pi, pi]. Works for any finite input, not just one turn away.
inline double wrap_angle(double angle) {
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double wrapped = std::remainder(angle, kTwoPi);  // in [-pi, pi]
  if (wrapped <= -std::numbers::pi) wrapped += kTwoPi;
  return wrapped;
}

constexpr double deg_to_rad(double degrees) { return degrees * std::numbers::pi / 180.0; }
constexpr double rad_to_deg(double radians) { return radians * 180.0 / std::numbers::pi; }

}  // namespace ekfslam
