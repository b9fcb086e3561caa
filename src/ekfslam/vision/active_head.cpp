#include "ekfslam/vision/active_head.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace ekfslam::vision {
namespace {

Eigen::Matrix3d rotation_z(double angle) {
  const double c = std::cos(angle);
  const double s = std::sin(angle);
  Eigen::Matrix3d R;
  R << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
  return R;
}

Eigen::Matrix3d rotation_y(double angle) {
  const double c = std::cos(angle);
  const double s = std::sin(angle);
  Eigen::Matrix3d R;
  R << c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c;
  return R;
}

// Columns: the OpenCV camera axes (x right, y down, z forward) in the camera body frame
// (x forward, y left, z up).
Eigen::Matrix3d body_from_optical() {
  Eigen::Matrix3d R;
  R << 0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0;
  return R;
}

}  // namespace

ActiveHead::ActiveHead(const HeadGeometry& geometry, const PinholeCamera& left,
                       const PinholeCamera& right)
    : geometry_(geometry), left_(left), right_(right) {
  if (!std::isfinite(geometry.H) || geometry.H < 0.0 || !std::isfinite(geometry.I) ||
      !(geometry.I > 0.0) || !std::isfinite(geometry.c)) {
    throw std::invalid_argument("ActiveHead: H must be >= 0, I > 0 and c finite");
  }
  if (left.is_distorted() || right.is_distorted()) {
    throw std::invalid_argument("ActiveHead: cameras must be undistorted (pinhole only)");
  }
}

CameraPose ActiveHead::camera_pose(HeadCamera which, const HeadAngles& angles) const {
  const bool is_left = which == HeadCamera::kLeft;
  const double side = is_left ? 1.0 : -1.0;
  const double vergence = is_left ? angles.left_vergence : angles.right_vergence;
  const Eigen::Matrix3d R_pan = rotation_z(angles.pan);
  const Eigen::Matrix3d R_tilt = rotation_y(-angles.tilt);
  const Eigen::Matrix3d R_vergence = rotation_z(-side * vergence);
  CameraPose pose;
  pose.rotation = R_pan * R_tilt * R_vergence * body_from_optical();
  pose.centre = R_pan * (Eigen::Vector3d(0.0, 0.0, geometry_.H) +
                         R_tilt * Eigen::Vector3d(0.0, side * geometry_.I / 2.0, geometry_.c));
  return pose;
}

Ray ActiveHead::pixel_ray(HeadCamera which, const CameraPose& pose, const Eigen::Vector2d& pixel,
                          Eigen::Matrix<double, 3, 2>* J_direction_pixel) const {
  return pinhole_ray(camera(which).camera_matrix(), pose.rotation, pose.centre, pixel,
                     J_direction_pixel);
}

Eigen::Vector2d ActiveHead::project(HeadCamera which, const CameraPose& pose,
                                    const Eigen::Vector3d& point,
                                    Eigen::Matrix<double, 2, 3>* J_point) const {
  const Eigen::Vector3d in_camera = pose.rotation.transpose() * (point - pose.centre);
  if (!PinholeCamera::is_in_front(in_camera)) {
    if (J_point != nullptr) J_point->setZero();
    return Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  }
  Eigen::Matrix<double, 2, 3> J_camera;
  const Eigen::Vector2d pixel = camera(which).project(in_camera, &J_camera);
  if (J_point != nullptr) *J_point = J_camera * pose.rotation.transpose();
  return pixel;
}

HeadTriangulation ActiveHead::triangulate(const HeadAngles& angles,
                                          const Eigen::Vector2d& left_pixel,
                                          const Eigen::Vector2d& right_pixel,
                                          double pixel_sigma) const {
  const CameraPose left_pose = camera_pose(HeadCamera::kLeft, angles);
  const CameraPose right_pose = camera_pose(HeadCamera::kRight, angles);
  Eigen::Matrix<double, 3, 2> J_left, J_right;
  const Ray left_ray = pixel_ray(HeadCamera::kLeft, left_pose, left_pixel, &J_left);
  const Ray right_ray = pixel_ray(HeadCamera::kRight, right_pose, right_pixel, &J_right);
  HeadTriangulation result;
  result.midpoint = triangulate_midpoint(left_ray, right_ray);
  result.point = result.midpoint.midpoint;
  const Eigen::Matrix2d pixel_covariance = Eigen::Matrix2d::Identity() * pixel_sigma * pixel_sigma;
  result.covariance = midpoint_covariance(midpoint_pixel_jacobian(result.midpoint, J_left, J_right),
                                          pixel_covariance, pixel_covariance);
  return result;
}

double ActiveHead::vergence_for_fixation(double distance) const {
  if (!(distance > 0.0)) throw std::invalid_argument("vergence_for_fixation: distance must be > 0");
  return std::atan(geometry_.I / 2.0 / distance);
}

}  // namespace ekfslam::vision
