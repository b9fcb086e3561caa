#pragma once
// Constant swing-rate prediction of the swing-angle paper (stereo camera on a rope
// shovel's revolving house), eqs. (2) and (3).
//
// Platform state x_v (12), eq. (2):
//   [0, 3)  o_c  camera origin in the world (the frame-0 camera frame)
//   [3, 6)  r_c  camera rotation vector, camera frame C_c = e^{r_c x} (camera to world)
//   [6, 9)  o_r  rotation centre: any point on the swing axis
//   9       phi_r    axis inclination (rad)
//   10      theta_r  axis azimuth (rad)
//   11      omega    swing rate (rad/s)
//
// Axis direction from inclination and azimuth (the paper names the angles but not the
// convention; we take the standard spherical one, inclination from +z, azimuth from
// +x towards +y):
//   a = (sin(phi_r) cos(theta_r), sin(phi_r) sin(theta_r), cos(phi_r)).
// The azimuth is undefined at inclination 0 or pi. Because the world frame is the
// first camera frame and the camera looks at the carbody roughly level, the swing
// axis lies near the camera's x-y plane (inclination near 90 degrees; the rendered
// swing_sample has about 117 degrees), far from that singularity.
//
// Prediction over dt: the house, and with it the camera, turns by alpha = omega dt
// about the axis through o_r (right-handed about a):
//   o_c' = o_r + R_s (o_c - o_r),   C_c' = R_s C_c,   R_s = exp(alpha a),
// i.e. r_c' = log(R_s exp(r_c)); o_r, phi_r, theta_r and omega stay (eq. (3): the rate
// is constant up to process noise; centre and axis are calibrated constants that may
// be given a random walk). The paper counts omega in radians per frame interval; with
// dt = 1 frame this is the same model. r_c' is returned on the principal branch
// |r_c'| <= pi, so it jumps to the equivalent vector when the camera passes half a
// turn from its frame-0 orientation, as a wrapped angle does; the Jacobian is that of
// the branch returned.

#include <Eigen/Core>

namespace ekfslam::models {

namespace swing_state {
inline constexpr Eigen::Index kCameraPosition = 0;
inline constexpr Eigen::Index kCameraRotation = 3;
inline constexpr Eigen::Index kRotationCentre = 6;
inline constexpr Eigen::Index kAxisInclination = 9;
inline constexpr Eigen::Index kAxisAzimuth = 10;
inline constexpr Eigen::Index kSwingRate = 11;
inline constexpr Eigen::Index kDim = 12;
}  // namespace swing_state

using SwingState = Eigen::Matrix<double, 12, 1>;
using SwingMatrix = Eigen::Matrix<double, 12, 12>;

/// Unit axis direction from inclination and azimuth (convention above), with its
/// optional 3x2 Jacobian with respect to (inclination, azimuth).
Eigen::Vector3d swing_axis_direction(double inclination, double azimuth,
                                     Eigen::Matrix<double, 3, 2>* J = nullptr);

/// (inclination in [0, pi], azimuth in (-pi, pi]) of a direction (need not be unit),
/// e.g. to initialise the state from a calibrated axis. Throws std::invalid_argument
/// for a zero or non-finite direction.
Eigen::Vector2d swing_axis_angles(const Eigen::Vector3d& direction);

/// The state after dt >= 0 seconds at constant swing rate, with the optional 12x12
/// Jacobian with respect to the state. Throws std::invalid_argument for negative or
/// non-finite dt or a non-finite state.
SwingState swing_rate_predict(const SwingState& state, double dt, SwingMatrix* J_state = nullptr);

/// Continuous-time process noise, as power spectral densities (variance per second).
struct SwingProcessNoise {
  /// The swing rate is a random walk driven by white angular acceleration of this
  /// density (rad^2/s^3): eq. (3)'s w_n. The paper's per-frame variance of w_n is
  /// swing_rate_psd * frame interval.
  double swing_rate_psd = 0.0;
  /// Random walk of the rotation centre (m^2/s), for a centre that is not fully trusted.
  double rotation_centre_psd = 0.0;
  /// Random walk of inclination and azimuth (rad^2/s).
  double axis_angle_psd = 0.0;
  /// Unmodelled camera motion (vibration of the mount): random walk of the camera
  /// position (m^2/s) and of its orientation about world axes (rad^2/s).
  double camera_position_psd = 0.0;
  double camera_rotation_psd = 0.0;
};

/// Process noise Q (12x12) to add to F P F^T for a prediction of `state` over dt.
/// The rate's random walk integrates into the swing angle: over dt,
///   cov(alpha, omega) = q [dt^3/3, dt^2/2; dt^2/2, dt],
/// and the angle part is mapped into camera position and rotation through the
/// prediction's derivative with respect to alpha. The random walks add q dt to their
/// own blocks (the camera rotation one through J_l^-1 of the predicted rotation
/// vector). Throws std::invalid_argument for negative or non-finite densities, or
/// the conditions of swing_rate_predict.
SwingMatrix swing_rate_process_noise(const SwingState& state, double dt,
                                     const SwingProcessNoise& noise);

}  // namespace ekfslam::models
