#pragma once
// The KOALA robot's active stereo head (KOALA paper, Fig. 8.3, after Davison's head):
// pan, tilt (elevation) and one vergence axis per camera; H the height of the head
// centre (the elevation axis) above the floor, I the distance between the two
// vergence axes, c the offset along either vergence axis between the elevation axis
// and the camera's optic axis.
//
// Kinematic chain, robot frame (x forward, y left, z up, origin on the floor under the
// robot centre):
//   robot --Rz(pan)--> pan frame (pan axis vertical through the robot centre)
//         --translate (0, 0, H), Ry(-tilt)--> tilt frame (elevation axis = its y axis;
//                                             positive tilt looks up)
//         --translate (0, +-I/2, 0)--> vergence axis (the tilt frame's z axis through
//                                      that point), left camera at +I/2 (y is left)
//         --Rz(-+vergence), translate (0, 0, c)--> camera body (x along the optic axis)
//         --optical axes--> the OpenCV camera frame (z forward, x right, y down).
// Positive vergence turns each camera towards the other: both at gamma fixate, at
// tilt 0, the point (I/2) / tan(gamma) ahead of the cameras' centres.
//
// Rays from pixels (for the midpoint triangulation) and projections of robot-frame
// points, both with their Jacobians; the head angles are taken as known exactly (the
// servos' read-back), so the triangulated point's covariance comes from the pixels.

#include <Eigen/Core>

#include "ekfslam/vision/pinhole_camera.hpp"
#include "ekfslam/vision/triangulation.hpp"

namespace ekfslam::vision {

struct HeadGeometry {
  double H = 0.30;  ///< elevation axis above the floor (m)
  double I = 0.12;  ///< distance between the vergence axes (m)
  double c = 0.03;  ///< optic axis offset along the vergence axis from the elevation axis (m)
};

struct HeadAngles {
  double pan = 0.0;             ///< rad, positive to the left (about +z)
  double tilt = 0.0;            ///< rad, positive up
  double left_vergence = 0.0;   ///< rad, positive towards the right camera
  double right_vergence = 0.0;  ///< rad, positive towards the left camera
};

enum class HeadCamera { kLeft, kRight };

/// A camera in the robot frame: x_robot = rotation * x_camera + centre (OpenCV camera axes).
struct CameraPose {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
};

/// The head's triangulation of one left-right pixel pair, in the robot frame.
struct HeadTriangulation {
  MidpointTriangulation midpoint;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();       ///< robot frame
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  ///< from the pixel noise
};

class ActiveHead {
 public:
  /// Throws std::invalid_argument for non-finite or negative H, I <= 0, non-finite c, or
  /// a distorted camera (the head works on undistorted images).
  ActiveHead(const HeadGeometry& geometry, const PinholeCamera& left, const PinholeCamera& right);

  const HeadGeometry& geometry() const { return geometry_; }
  const PinholeCamera& camera(HeadCamera which) const {
    return which == HeadCamera::kLeft ? left_ : right_;
  }

  /// The camera's pose in the robot frame for the given head angles.
  CameraPose camera_pose(HeadCamera which, const HeadAngles& angles) const;

  /// The line of sight of a pixel in the robot frame, with d(direction)/d(pixel).
  Ray pixel_ray(HeadCamera which, const CameraPose& pose, const Eigen::Vector2d& pixel,
                Eigen::Matrix<double, 3, 2>* J_direction_pixel = nullptr) const;

  /// Robot-frame point -> pixel, optional d(pixel)/d(point) (2x3). NaN pixels for
  /// points behind the camera.
  Eigen::Vector2d project(HeadCamera which, const CameraPose& pose, const Eigen::Vector3d& point,
                          Eigen::Matrix<double, 2, 3>* J_point = nullptr) const;

  /// Midpoint of closest approach of the left and right pixels' rays; covariance from
  /// independent isotropic pixel noise of pixel_sigma (px) in each image.
  HeadTriangulation triangulate(const HeadAngles& angles, const Eigen::Vector2d& left_pixel,
                                const Eigen::Vector2d& right_pixel, double pixel_sigma) const;

  /// The vergence (both cameras) whose optic axes meet `distance` ahead of the
  /// cameras' centres: atan((I/2) / distance).
  double vergence_for_fixation(double distance) const;

 private:
  HeadGeometry geometry_;
  PinholeCamera left_;
  PinholeCamera right_;
};

}  // namespace ekfslam::vision
