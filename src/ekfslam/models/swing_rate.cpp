#include "ekfslam/models/swing_rate.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "ekfslam/core/angles.hpp"
#include "ekfslam/core/so3.hpp"

namespace ekfslam::models {

using namespace swing_state;  // state indices, this file only

namespace {

// The prediction and the partial derivatives everything else is built from.
struct SwingPrediction {
  SwingState state;
  Eigen::Vector3d axis;                   // a
  Eigen::Matrix<double, 3, 2> J_axis;     // da / d(inclination, azimuth)
  Eigen::Matrix3d swing_rotation;         // R_s = exp(alpha a)
  Eigen::Matrix3d position_wrt_swing;     // d o_c' / d(alpha a)
  Eigen::Matrix3d rotation_wrt_swing;     // d r_c' / d(alpha a)
  Eigen::Matrix3d rotation_wrt_rotation;  // d r_c' / d r_c
};

void require_valid(const SwingState& state, double dt, const char* what) {
  if (!(dt >= 0.0) || !std::isfinite(dt)) {
    throw std::invalid_argument(std::string(what) + ": dt must be non-negative and finite");
  }
  if (!state.allFinite()) {
    throw std::invalid_argument(std::string(what) + ": state must be finite");
  }
}

SwingPrediction predict_with_parts(const SwingState& state, double dt) {
  SwingPrediction out;
  const Eigen::Vector3d camera_position = state.segment<3>(kCameraPosition);
  const Eigen::Vector3d camera_rotation = state.segment<3>(kCameraRotation);
  const Eigen::Vector3d centre = state.segment<3>(kRotationCentre);
  out.axis = swing_axis_direction(state(kAxisInclination), state(kAxisAzimuth), &out.J_axis);
  const Eigen::Vector3d swing = state(kSwingRate) * dt * out.axis;  // rotation vector alpha a
  out.swing_rotation = so3::exp(swing);

  const Eigen::Vector3d arm = camera_position - centre;
  const Eigen::Vector3d new_rotation = so3::log(out.swing_rotation * so3::exp(camera_rotation));
  out.state = state;
  out.state.segment<3>(kCameraPosition) = centre + out.swing_rotation * arm;
  out.state.segment<3>(kCameraRotation) = new_rotation;

  out.position_wrt_swing = so3::exp_times_point_jacobian(swing, arm);
  // exp(s + d) exp(r) ~= exp(J_l(s) d) exp(r'), so d r' = J_l^-1(r') J_l(s) d;
  // exp(s) exp(r + d) ~= exp(r') exp(J_r(r) d), so d r' = J_r^-1(r') J_r(r) d.
  const Eigen::Matrix3d J_l_inverse_new = so3::left_jacobian_inverse(new_rotation);
  out.rotation_wrt_swing = J_l_inverse_new * so3::left_jacobian(swing);
  out.rotation_wrt_rotation =
      so3::right_jacobian_inverse(new_rotation) * so3::right_jacobian(camera_rotation);
  return out;
}

}  // namespace

Eigen::Vector3d swing_axis_direction(double inclination, double azimuth,
                                     Eigen::Matrix<double, 3, 2>* J) {
  const double si = std::sin(inclination);
  const double ci = std::cos(inclination);
  const double sa = std::sin(azimuth);
  const double ca = std::cos(azimuth);
  if (J) {
    *J << ci * ca, -si * sa,  //
        ci * sa, si * ca,     //
        -si, 0.0;
  }
  return Eigen::Vector3d(si * ca, si * sa, ci);
}

Eigen::Vector2d swing_axis_angles(const Eigen::Vector3d& direction) {
  if (!direction.allFinite() || direction.norm() == 0.0) {
    throw std::invalid_argument("swing_axis_angles: direction must be finite and non-zero");
  }
  const double inclination = std::atan2(direction.head<2>().norm(), direction.z());
  const double azimuth = wrap_angle(std::atan2(direction.y(), direction.x()));
  return Eigen::Vector2d(inclination, azimuth);
}

SwingState swing_rate_predict(const SwingState& state, double dt, SwingMatrix* J_state) {
  require_valid(state, dt, "swing_rate_predict");
  const SwingPrediction p = predict_with_parts(state, dt);
  if (J_state) {
    const double alpha = state(kSwingRate) * dt;
    // d(alpha a) / d(inclination, azimuth) and d(alpha a) / d omega.
    const Eigen::Matrix<double, 3, 2> swing_wrt_axis_angles = alpha * p.J_axis;
    const Eigen::Vector3d swing_wrt_rate = dt * p.axis;

    SwingMatrix& J = *J_state;
    J.setIdentity();
    J.block<3, 3>(kCameraPosition, kCameraPosition) = p.swing_rotation;
    J.block<3, 3>(kCameraPosition, kRotationCentre) =
        Eigen::Matrix3d::Identity() - p.swing_rotation;
    J.block<3, 2>(kCameraPosition, kAxisInclination) = p.position_wrt_swing * swing_wrt_axis_angles;
    J.block<3, 1>(kCameraPosition, kSwingRate) = p.position_wrt_swing * swing_wrt_rate;
    J.block<3, 3>(kCameraRotation, kCameraRotation) = p.rotation_wrt_rotation;
    J.block<3, 2>(kCameraRotation, kAxisInclination) = p.rotation_wrt_swing * swing_wrt_axis_angles;
    J.block<3, 1>(kCameraRotation, kSwingRate) = p.rotation_wrt_swing * swing_wrt_rate;
  }
  return p.state;
}

SwingMatrix swing_rate_process_noise(const SwingState& state, double dt,
                                     const SwingProcessNoise& noise) {
  require_valid(state, dt, "swing_rate_process_noise");
  for (double density : {noise.swing_rate_psd, noise.rotation_centre_psd, noise.axis_angle_psd,
                         noise.camera_position_psd, noise.camera_rotation_psd}) {
    if (!(density >= 0.0) || !std::isfinite(density)) {
      throw std::invalid_argument(
          "swing_rate_process_noise: spectral densities must be non-negative and finite");
    }
  }
  const SwingPrediction p = predict_with_parts(state, dt);
  SwingMatrix Q = SwingMatrix::Zero();

  // Integrated random walk of the rate: noise (delta alpha, delta omega) with the
  // covariance of a constant-velocity model, entering through d f / d alpha and the
  // rate itself.
  Eigen::Matrix<double, 12, 2> G = Eigen::Matrix<double, 12, 2>::Zero();
  G.block<3, 1>(kCameraPosition, 0) = p.position_wrt_swing * p.axis;
  G.block<3, 1>(kCameraRotation, 0) = p.rotation_wrt_swing * p.axis;
  G(kSwingRate, 1) = 1.0;
  const double q = noise.swing_rate_psd;
  Eigen::Matrix2d angle_rate_covariance;
  angle_rate_covariance << q * dt * dt * dt / 3.0, q * dt * dt / 2.0,  //
      q * dt * dt / 2.0, q * dt;
  Q += G * angle_rate_covariance * G.transpose();

  Q.block<3, 3>(kRotationCentre, kRotationCentre).diagonal().array() +=
      noise.rotation_centre_psd * dt;
  Q(kAxisInclination, kAxisInclination) += noise.axis_angle_psd * dt;
  Q(kAxisAzimuth, kAxisAzimuth) += noise.axis_angle_psd * dt;
  Q.block<3, 3>(kCameraPosition, kCameraPosition).diagonal().array() +=
      noise.camera_position_psd * dt;
  // A small world-frame rotation d of the camera, exp(d) C', moves r' by J_l^-1(r') d.
  const Eigen::Matrix3d J_l_inverse =
      so3::left_jacobian_inverse(p.state.segment<3>(kCameraRotation));
  Q.block<3, 3>(kCameraRotation, kCameraRotation) +=
      noise.camera_rotation_psd * dt * J_l_inverse * J_l_inverse.transpose();
  return Q;
}

}  // namespace ekfslam::models
