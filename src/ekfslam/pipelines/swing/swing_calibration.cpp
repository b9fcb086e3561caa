#include "ekfslam/pipelines/swing/swing_calibration.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>
#include <stdexcept>

#include "ekfslam/core/so3.hpp"
#include "ekfslam/models/swing_rate.hpp"

namespace ekfslam::pipelines::swing {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;

// 1 + 2 sum_k rho_k over the initial positive lags of the residual series' autocorrelation
// (Geyer's initial positive sequence): how many times the variance of a mean exceeds the
// white-noise sigma^2 / n when successive residuals are correlated. The calibration poses
// are tracked against a few clusters, whose structure errors (one stereo keyframe each)
// every pose against that cluster shares, so their residuals correlate over tens of frames.
double correlation_inflation(const std::vector<Eigen::Vector3d>& residuals) {
  const std::size_t n = residuals.size();
  double variance = 0.0;
  for (const Eigen::Vector3d& r : residuals) variance += r.squaredNorm();
  if (!(variance > 0.0) || n < 3) return 1.0;
  double factor = 1.0;
  for (std::size_t lag = 1; lag < n / 2; ++lag) {
    double covariance = 0.0;
    for (std::size_t i = 0; i + lag < n; ++i) covariance += residuals[i].dot(residuals[i + lag]);
    const double rho = covariance / variance;
    if (rho <= 0.0) break;
    factor += 2.0 * rho;
  }
  return factor;
}

}  // namespace

SwingAxisFit fit_swing_axis(const std::vector<Eigen::Matrix3d>& camera_rotations,
                            const std::vector<Eigen::Vector3d>& camera_positions,
                            const SwingAxisFitOptions& options,
                            const std::optional<Eigen::Vector3d>& down_hint,
                            const std::vector<double>& rotation_variances) {
  const std::size_t n = camera_rotations.size();
  if (n != camera_positions.size()) {
    throw std::invalid_argument("fit_swing_axis: " + std::to_string(n) + " rotations but " +
                                std::to_string(camera_positions.size()) + " positions");
  }
  if (n < 3) {
    throw std::invalid_argument("fit_swing_axis: calibration swing too small to fix the axis: " +
                                std::to_string(n) + " poses (need >= 3)");
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!camera_rotations[i].allFinite() || !camera_positions[i].allFinite()) {
      throw std::invalid_argument("fit_swing_axis: non-finite pose " + std::to_string(i));
    }
  }
  if (!rotation_variances.empty() && rotation_variances.size() != n) {
    throw std::invalid_argument("fit_swing_axis: " + std::to_string(n) + " poses but " +
                                std::to_string(rotation_variances.size()) + " rotation variances");
  }
  // Relative weights 1 / variance, normalised to mean 1 (pose 0, the reference, has
  // variance 0 and a zero rotation vector: it gets the mean weight).
  std::vector<double> weight(n, 1.0);
  if (!rotation_variances.empty()) {
    double sum = 0.0;
    std::size_t count = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const double v = rotation_variances[i];
      if (!std::isfinite(v) || v < 0.0) {
        throw std::invalid_argument("fit_swing_axis: rotation variance of pose " +
                                    std::to_string(i) + " is negative or not finite");
      }
      weight[i] = v > 0.0 ? 1.0 / v : 0.0;
      if (v > 0.0) {
        sum += weight[i];
        ++count;
      }
    }
    const double mean = count > 0 ? sum / static_cast<double>(count) : 1.0;
    for (std::size_t i = 0; i < n; ++i) weight[i] = weight[i] > 0.0 ? weight[i] / mean : 1.0;
  }
  if (down_hint && (!down_hint->allFinite() || down_hint->norm() == 0.0)) {
    throw std::invalid_argument("fit_swing_axis: down hint must be finite and non-zero");
  }

  // Relative rotations Q_i = C_i C_0^T = exp(alpha_i a): their rotation vectors q_i are
  // alpha_i a. The axis is the principal eigenvector of sum q_i q_i^T (weight alpha^2).
  const Eigen::Matrix3d reference_rotation = camera_rotations[0];
  std::vector<Eigen::Vector3d> relative(n);
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    relative[i] = so3::log(camera_rotations[i] * reference_rotation.transpose());
    scatter += weight[i] * relative[i] * relative[i].transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(scatter);
  Eigen::Vector3d axis = eigen.eigenvectors().col(2).normalized();

  std::vector<double> alpha(n);
  for (std::size_t i = 0; i < n; ++i) alpha[i] = axis.dot(relative[i]);
  const auto [min_alpha, max_alpha] = std::minmax_element(alpha.begin(), alpha.end());
  const double span = *max_alpha - *min_alpha;
  if (!(span >= options.min_span_deg * kDegree)) {
    std::ostringstream message;
    message.setf(std::ios::fixed);
    message.precision(2);
    message << "fit_swing_axis: calibration swing too small to fix the axis: span "
            << span / kDegree << " deg < min " << options.min_span_deg << " deg (" << n
            << " poses)";
    throw std::invalid_argument(message.str());
  }

  // Orientation: carbody (down hint) on the negative side, else first real swing positive.
  bool flip = false;
  if (down_hint) {
    flip = down_hint->dot(axis) > 0.0;
  } else {
    for (const double a : alpha) {
      if (std::abs(a) > 1.0 * kDegree) {
        flip = a < 0.0;
        break;
      }
    }
  }
  if (flip) {
    axis = -axis;
    for (double& a : alpha) a = -a;
  }

  // Axis covariance: the components of q_i normal to the axis are noise; the axis tilt
  // da (normal to a) estimated from q_i = alpha_i (a + da) + e_i has
  // cov(da) = sigma_q^2 / sum alpha_i^2 on the plane normal to a, with sigma_q^2 per
  // normal component from the scatter's two small eigenvalues.
  double sum_alpha2 = 0.0;
  double normal_residual2 = 0.0;
  double rotation_residual2 = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    sum_alpha2 += weight[i] * alpha[i] * alpha[i];
    const Eigen::Vector3d normal_part = relative[i] - alpha[i] * axis;
    normal_residual2 += weight[i] * normal_part.squaredNorm();
    const Eigen::Vector3d misfit = so3::log(so3::exp(alpha[i] * axis).transpose() *
                                            camera_rotations[i] * reference_rotation.transpose());
    rotation_residual2 += misfit.squaredNorm();
  }
  const double normal_dof = std::max(1.0, 2.0 * static_cast<double>(n - 1) - 2.0);
  const double sigma_q2 = normal_residual2 / normal_dof;
  const Eigen::Matrix3d normal_projector = Eigen::Matrix3d::Identity() - axis * axis.transpose();
  std::vector<Eigen::Vector3d> normal_residuals(n);
  for (std::size_t i = 0; i < n; ++i) normal_residuals[i] = relative[i] - alpha[i] * axis;
  const double axis_inflation =
      options.correlated_errors ? correlation_inflation(normal_residuals) : 1.0;
  const Eigen::Matrix3d axis_covariance = axis_inflation * sigma_q2 / sum_alpha2 * normal_projector;

  // Centre: o_r = o_0 + B u in the plane through o_0 normal to the axis (the component
  // along the axis is unobservable). o_i - o_r = R_i (o_0 - o_r) gives
  //   (I - R_i) B u = o_i - o_0,   R_i = exp(alpha_i a).
  Eigen::Matrix<double, 3, 2> basis;
  {
    const Eigen::Vector3d helper =
        std::abs(axis.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
    basis.col(0) = axis.cross(helper).normalized();
    basis.col(1) = axis.cross(basis.col(0));
  }
  const Eigen::Vector3d origin0 = camera_positions[0];
  Eigen::MatrixXd design(3 * n, 2);
  Eigen::VectorXd target(3 * n);
  std::vector<Eigen::Matrix3d> swing_rotation(n);
  for (std::size_t i = 0; i < n; ++i) {
    swing_rotation[i] = so3::exp(alpha[i] * axis);
    const Eigen::Index row = static_cast<Eigen::Index>(3 * i);
    design.block<3, 2>(row, 0) = (Eigen::Matrix3d::Identity() - swing_rotation[i]) * basis;
    target.segment<3>(row) = camera_positions[i] - origin0;
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(design);
  const Eigen::Vector2d offset = qr.solve(target);
  const Eigen::Vector3d centre = origin0 + basis * offset;

  double position_residual2 = 0.0;
  std::vector<Eigen::Vector3d> position_residuals(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d predicted = centre + swing_rotation[i] * (origin0 - centre);
    position_residuals[i] = camera_positions[i] - predicted;
    position_residual2 += position_residuals[i].squaredNorm();
  }
  const double centre_inflation =
      options.correlated_errors ? correlation_inflation(position_residuals) : 1.0;
  // Centre covariance sigma_p^2 (D^T D)^-1 with sigma_p^2 the residual variance per
  // coordinate (3 n equations, 2 unknowns; pose 0 fits exactly so 3 (n - 1) count).
  const double position_dof = std::max(1.0, 3.0 * static_cast<double>(n - 1) - 2.0);
  const double sigma_p2 = position_residual2 / position_dof;
  const Eigen::Matrix2d normal_matrix = design.transpose() * design;
  const Eigen::Matrix2d offset_covariance = centre_inflation * sigma_p2 * normal_matrix.inverse();

  SwingAxisFit fit;
  fit.centre = centre;
  fit.direction = axis;
  const Eigen::Vector2d angles = models::swing_axis_angles(axis);
  fit.inclination = angles(0);
  fit.azimuth = angles(1);
  fit.radius = (origin0 - centre).norm();
  fit.span_rad = span;
  fit.rms_residual_m = std::sqrt(position_residual2 / static_cast<double>(n));
  fit.rms_rotation_residual_rad = std::sqrt(rotation_residual2 / static_cast<double>(n));
  fit.swing_angles_rad = alpha;
  fit.axis_covariance_inflation = axis_inflation;
  fit.centre_covariance_inflation = centre_inflation;

  // (inclination, azimuth) from the tilt: da = A d(angles), A = d direction / d angles
  // (columns normal to a, |A_0| = 1, |A_1| = sin(inclination)): d(angles) = A^+ da.
  Eigen::Matrix<double, 3, 2> direction_jacobian;
  models::swing_axis_direction(fit.inclination, fit.azimuth, &direction_jacobian);
  const Eigen::Matrix<double, 2, 3> pseudo_inverse =
      (direction_jacobian.transpose() * direction_jacobian).inverse() *
      direction_jacobian.transpose();
  Eigen::Matrix2d angle_covariance = pseudo_inverse * axis_covariance * pseudo_inverse.transpose();
  angle_covariance +=
      options.min_axis_std_rad * options.min_axis_std_rad * Eigen::Matrix2d::Identity();
  fit.covariance.setZero();
  fit.covariance.topLeftCorner<3, 3>() =
      basis * offset_covariance * basis.transpose() +
      options.min_centre_std_m * options.min_centre_std_m * Eigen::Matrix3d::Identity();
  fit.covariance.bottomRightCorner<2, 2>() = angle_covariance;
  return fit;
}

}  // namespace ekfslam::pipelines::swing
