#pragma once
// A planar robot (x, y, phi) observing a 3D point landmark (X, Y, Z), the KOALA robot's
// measurement (KOALA paper, section 8.3): the stereo head gives the landmark in the
// robot frame (x forward, y left, z up, origin on the floor under the robot centre),
//   z = [ R(phi)^T ([X, Y] - [x, y]) ;  Z ],
// and the inverse model (landmark initialisation) is
//   [X, Y] = [x, y] + R(phi) z_xy,  Z = z_z.
// The landmark's height does not depend on the pose: the robot drives on a level floor.

#include <Eigen/Core>

namespace ekfslam::models {

/// z = landmark in the robot frame. Optional Jacobians with respect to the pose (3x3)
/// and the landmark (3x3). Throws std::invalid_argument for non-finite input.
Eigen::Vector3d planar_point_observe(const Eigen::Vector3d& pose, const Eigen::Vector3d& landmark,
                                     Eigen::Matrix3d* J_pose = nullptr,
                                     Eigen::Matrix3d* J_landmark = nullptr);

/// The landmark that the robot at `pose` measures at z, with optional Jacobians with
/// respect to the pose and z. Throws std::invalid_argument for non-finite input.
Eigen::Vector3d planar_point_inverse(const Eigen::Vector3d& pose, const Eigen::Vector3d& z,
                                     Eigen::Matrix3d* J_pose = nullptr,
                                     Eigen::Matrix3d* J_z = nullptr);

}  // namespace ekfslam::models
