#pragma once
// Rotation centre and axis from the calibration swing, the swing-angle paper's III-C:
// "The shovel makes a small calibration swing of approximately +/- 25 degrees during
// which the camera pose is tracked. The tracked trajectory arc of the camera is then used
// to estimate the rotation centre and axis."
//
// Model (world = frame-0 camera frame, C_i camera-to-world, o_i camera origin):
//   C_i = R(alpha_i, a) C_0,   o_i = o_r + R(alpha_i, a) (o_0 - o_r).
// Axis direction a: every relative rotation C_i C_0^T = exp(alpha_i a) has the rotation
// axis a (sign by the sign of alpha_i). a is the principal eigenvector of the scatter
// sum_i alpha_i^2 n_i n_i^T of the relative rotation axes n_i (the angle-squared weight
// matches the axis noise, which falls as 1/alpha_i); pose-noise affects it as
// sigma_rot / |alpha|. (The arc's plane normal, the smallest eigenvector of the
// positions' scatter, is not used: on a 50 deg arc it was worse, 0.94 against 0.82 deg on
// rendered seq 1.)
// Centre: linear least squares over all poses of (I - R_i)(o_r) = o_i - R_i o_0, i.e.
// o_i - o_r = R_i (o_0 - o_r), with R_i = exp(alpha_i a) the fitted rotations; the
// component along a is unobservable and is fixed by taking the foot point nearest o_0
// (the point of the axis in the camera's arc plane).
//
// Orientation: with a down hint d (e.g. feature centroid - camera), a is flipped so that
// d . a < 0 (the carbody lies on the negative side, axis "up" towards the house);
// without, so that the first pose with |alpha| > 1 deg has a positive swing.
//
// Covariance of (centre, inclination, azimuth): from the residual scatter of the two
// linear fits (rotation axes; centre equations), inflated for the residuals' correlation
// in time (poses against one cluster share its structure error), propagated to
// (inclination, azimuth) through models::swing_axis_angles' Jacobian; see the .cpp.

#include <Eigen/Core>
#include <optional>
#include <vector>

namespace ekfslam::pipelines::swing {

struct SwingAxisFit {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  ///< point on the axis nearest o_0
  /// Unit axis, oriented by the down hint when given, else by the first swing being positive.
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
  double inclination = 0.0;  ///< of direction, models::swing_axis_angles
  double azimuth = 0.0;
  double radius = 0.0;                     ///< camera (o_0) distance from the axis
  double span_rad = 0.0;                   ///< largest angle between tracked poses about the axis
  double rms_residual_m = 0.0;             ///< rms of |o_i - o_r - R_i (o_0 - o_r)| over the poses
  double rms_rotation_residual_rad = 0.0;  ///< rms angle of (exp(alpha_i a))^T C_i C_0^T
  std::vector<double> swing_angles_rad;    ///< alpha_i of every pose (alpha_0 = 0)
  /// Factors applied to the white-noise covariances for correlated residuals (1: none).
  double axis_covariance_inflation = 1.0;
  double centre_covariance_inflation = 1.0;
  /// Covariance of (centre x, y, z, inclination, azimuth), for the filter's P0.
  Eigen::Matrix<double, 5, 5> covariance = Eigen::Matrix<double, 5, 5>::Zero();
};

struct SwingAxisFitOptions {
  double min_span_deg = 10.0;
  /// Floors on the covariance (noise-free input would give zero): standard deviations
  /// added in quadrature to the centre (m) and to the axis angles (rad).
  double min_centre_std_m = 1e-4;
  double min_axis_std_rad = 1e-5;
  /// Inflate the covariances by the residuals' autocorrelation (1 + 2 sum of the initial
  /// positive autocorrelations): poses tracked against one cluster share its structure
  /// error, so their errors are not independent. false: the white-noise covariance.
  /// On rendered seq 1 the white-noise axis std was 0.04 deg against a 0.82 deg error.
  bool correlated_errors = true;
};

/// Fits the axis to the camera poses (camera-to-world rotations and origins; pose 0 is the
/// reference) tracked during the calibration swing. Throws std::invalid_argument (message
/// "calibration swing too small to fix the axis: span X deg < min Y deg") when the span is
/// below min_span_deg, for fewer than 3 poses, mismatched sizes or non-finite input.
/// rotation_variances (optional, one per pose, rad^2): each pose's rotation error variance;
/// the axis fit then weights every pose by its inverse (a pose tracked from 19 matches far
/// from its cluster's keyframe counts less than one from 300).
SwingAxisFit fit_swing_axis(const std::vector<Eigen::Matrix3d>& camera_rotations,
                            const std::vector<Eigen::Vector3d>& camera_positions,
                            const SwingAxisFitOptions& options = {},
                            const std::optional<Eigen::Vector3d>& down_hint = std::nullopt,
                            const std::vector<double>& rotation_variances = {});

}  // namespace ekfslam::pipelines::swing
