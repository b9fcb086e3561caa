#pragma once
// Relative 3D point observation of the swing-angle paper, eq. (4):
//
//   [z; 1] = [C_c  o_c; 0 0 0 1]^-1 [o_l; 1] + [v; 1]   =>   z = C_c^T (o_l - o_c) + v
//
// with the camera frame C_c = e^{r_c x} (camera-to-world rotation, its columns the
// camera axes in world coordinates), o_c the camera origin and o_l the landmark's
// world position: the landmark in camera coordinates. The inverse (used to add a
// landmark from a measurement) is o_l = o_c + C_c z.

#include <Eigen/Core>

namespace ekfslam::models {

/// z = exp(r)^T (point - t): a world point in the frame of a camera at position t
/// with rotation vector r. Optional Jacobians with respect to t, r and the point:
///   dz/dt = -R^T,  dz/dr = hat(z) J_r(r),  dz/dpoint = R^T.
/// Throws std::invalid_argument for non-finite input.
Eigen::Vector3d relative_point_observe(const Eigen::Vector3d& camera_position,
                                       const Eigen::Vector3d& camera_rotation,
                                       const Eigen::Vector3d& point,
                                       Eigen::Matrix3d* J_position = nullptr,
                                       Eigen::Matrix3d* J_rotation = nullptr,
                                       Eigen::Matrix3d* J_point = nullptr);

/// point = t + exp(r) z: the world point that the camera measures at z. Optional
/// Jacobians with respect to t, r and z:
///   dpoint/dt = I,  dpoint/dr = -R hat(z) J_r(r),  dpoint/dz = R.
/// Throws std::invalid_argument for non-finite input.
Eigen::Vector3d relative_point_inverse(const Eigen::Vector3d& camera_position,
                                       const Eigen::Vector3d& camera_rotation,
                                       const Eigen::Vector3d& z,
                                       Eigen::Matrix3d* J_position = nullptr,
                                       Eigen::Matrix3d* J_rotation = nullptr,
                                       Eigen::Matrix3d* J_z = nullptr);

}  // namespace ekfslam::models
