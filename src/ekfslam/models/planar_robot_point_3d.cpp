#include "ekfslam/models/planar_robot_point_3d.hpp"

#include <cmath>
#include <stdexcept>

namespace ekfslam::models {

Eigen::Vector3d planar_point_observe(const Eigen::Vector3d& pose, const Eigen::Vector3d& landmark,
                                     Eigen::Matrix3d* J_pose, Eigen::Matrix3d* J_landmark) {
  if (!pose.allFinite() || !landmark.allFinite()) {
    throw std::invalid_argument("planar_point_observe: non-finite pose or landmark");
  }
  const double c = std::cos(pose(2));
  const double s = std::sin(pose(2));
  const double dx = landmark(0) - pose(0);
  const double dy = landmark(1) - pose(1);
  const Eigen::Vector3d z(c * dx + s * dy, -s * dx + c * dy, landmark(2));
  if (J_pose != nullptr) {
    *J_pose << -c, -s, z(1),  //
        s, -c, -z(0),         //
        0.0, 0.0, 0.0;
  }
  if (J_landmark != nullptr) {
    *J_landmark << c, s, 0.0,  //
        -s, c, 0.0,            //
        0.0, 0.0, 1.0;
  }
  return z;
}

Eigen::Vector3d planar_point_inverse(const Eigen::Vector3d& pose, const Eigen::Vector3d& z,
                                     Eigen::Matrix3d* J_pose, Eigen::Matrix3d* J_z) {
  if (!pose.allFinite() || !z.allFinite()) {
    throw std::invalid_argument("planar_point_inverse: non-finite pose or measurement");
  }
  const double c = std::cos(pose(2));
  const double s = std::sin(pose(2));
  const double rx = c * z(0) - s * z(1);
  const double ry = s * z(0) + c * z(1);
  if (J_pose != nullptr) {
    *J_pose << 1.0, 0.0, -ry,  //
        0.0, 1.0, rx,          //
        0.0, 0.0, 0.0;
  }
  if (J_z != nullptr) {
    *J_z << c, -s, 0.0,  //
        s, c, 0.0,       //
        0.0, 0.0, 1.0;
  }
  return {pose(0) + rx, pose(1) + ry, z(2)};
}

}  // namespace ekfslam::models
