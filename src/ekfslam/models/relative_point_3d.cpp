#include "ekfslam/models/relative_point_3d.hpp"

#include <stdexcept>
#include <string>

#include "ekfslam/core/so3.hpp"

namespace ekfslam::models {
namespace {

void require_finite(const Eigen::Vector3d& t, const Eigen::Vector3d& r, const Eigen::Vector3d& p,
                    const char* what) {
  if (!t.allFinite() || !r.allFinite() || !p.allFinite()) {
    throw std::invalid_argument(std::string(what) + ": camera pose and point must be finite");
  }
}

}  // namespace

Eigen::Vector3d relative_point_observe(const Eigen::Vector3d& camera_position,
                                       const Eigen::Vector3d& camera_rotation,
                                       const Eigen::Vector3d& point, Eigen::Matrix3d* J_position,
                                       Eigen::Matrix3d* J_rotation, Eigen::Matrix3d* J_point) {
  require_finite(camera_position, camera_rotation, point, "relative_point_observe");
  const Eigen::Matrix3d R = so3::exp(camera_rotation);
  const Eigen::Vector3d z = R.transpose() * (point - camera_position);
  if (J_position) *J_position = -R.transpose();
  if (J_point) *J_point = R.transpose();
  if (J_rotation) {
    // exp(r + d) ~= R exp(J_r d), so z(r + d) ~= exp(-J_r d) z ~= z + hat(z) J_r d.
    *J_rotation = so3::hat(z) * so3::right_jacobian(camera_rotation);
  }
  return z;
}

Eigen::Vector3d relative_point_inverse(const Eigen::Vector3d& camera_position,
                                       const Eigen::Vector3d& camera_rotation,
                                       const Eigen::Vector3d& z, Eigen::Matrix3d* J_position,
                                       Eigen::Matrix3d* J_rotation, Eigen::Matrix3d* J_z) {
  require_finite(camera_position, camera_rotation, z, "relative_point_inverse");
  const Eigen::Matrix3d R = so3::exp(camera_rotation);
  if (J_position) *J_position = Eigen::Matrix3d::Identity();
  if (J_z) *J_z = R;
  if (J_rotation) *J_rotation = so3::exp_times_point_jacobian(camera_rotation, z);
  return camera_position + R * z;
}

}  // namespace ekfslam::models
