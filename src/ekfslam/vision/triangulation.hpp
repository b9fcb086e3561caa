#pragma once
// Midpoint of closest approach (KOALA system, section 8.3, after Davison's active
// head): two lines of sight from cameras that need not be rectified meet, in
// practice, only nearly; the 3D point is taken as the midpoint of the shortest
// segment between them, and that segment's length says how well they met.
//
// Rays are plain origin + direction in one common frame, so any camera model (the
// KOALA head with its pan, tilt and vergence, a distorted pinhole, a rectified
// rig) builds them: the caller back-projects its pixel and, for covariance
// propagation, hands over d(direction)/d(pixel) (3x2).
//
// With p1(s) = o1 + s d1, p2(t) = o2 + t d2, w = o1 - o2 and
//   a = d1.d1, b = d1.d2, c = d2.d2, d = d1.w, e = d2.w, D = ac - b^2,
// the closest points are at s = (be - cd)/D and t = (ae - bd)/D, and the midpoint
// is m = (p1(s) + p2(t))/2. D = a c sin^2(angle between the rays) vanishes for
// parallel rays, where the midpoint is undefined (a point at infinity).

#include <Eigen/Core>

namespace ekfslam::vision {

/// A line of sight: points origin + s * direction, s > 0 in front of the camera.
/// The direction need not be unit length.
struct Ray {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();
};

struct MidpointOptions {
  /// Rays whose angle is below this (radians) are flagged near-parallel: the
  /// depth along them is then ill-conditioned (1 mrad ~ 0.06 deg: a 12 cm
  /// baseline puts such a point beyond ~120 m).
  double min_ray_angle = 1e-3;
};

struct MidpointTriangulation {
  Eigen::Vector3d midpoint = Eigen::Vector3d::Zero();
  /// |p1(s) - p2(t)|: zero for rays that intersect; the quality measure.
  double segment_length = 0.0;
  /// Ray parameters of the closest points (in units of each ray's direction);
  /// negative means behind that camera.
  double s = 0.0;
  double t = 0.0;
  /// Angle between the rays (radians, in [0, pi]).
  double ray_angle = 0.0;
  /// Angle below options.min_ray_angle: s and t (and the midpoint) are unreliable.
  /// For exactly parallel rays s = 0 and t is the foot of o1 on ray 2.
  bool near_parallel = false;
  /// Both closest points lie in front of their cameras (s > 0 and t > 0).
  bool in_front = false;

  /// Jacobians of the midpoint with respect to each ray's origin and direction
  /// (large when near_parallel, zero when the rays are parallel to rounding).
  Eigen::Matrix3d J_origin1 = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d J_direction1 = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d J_origin2 = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d J_direction2 = Eigen::Matrix3d::Zero();
};

/// The midpoint of closest approach of two rays, its quality figures and its
/// Jacobians with respect to the rays. Throws std::invalid_argument for non-finite
/// input or a zero direction.
MidpointTriangulation triangulate_midpoint(const Ray& ray1, const Ray& ray2,
                                           const MidpointOptions& options = {});

/// d(midpoint)/d[u1 v1 u2 v2] (3x4) by the chain rule through the callers' ray
/// Jacobians d(direction_i)/d(pixel_i) (3x2 each; origins do not move with the pixel
/// for a central camera).
Eigen::Matrix<double, 3, 4> midpoint_pixel_jacobian(
    const MidpointTriangulation& triangulation,
    const Eigen::Matrix<double, 3, 2>& J_direction1_pixel1,
    const Eigen::Matrix<double, 3, 2>& J_direction2_pixel2);

/// Covariance of the midpoint from the pixel covariances of the two image points
/// (independent): J1 S1 J1^T + J2 S2 J2^T with J_i the 3x2 blocks of the pixel
/// Jacobian.
Eigen::Matrix3d midpoint_covariance(const Eigen::Matrix<double, 3, 4>& pixel_jacobian,
                                    const Eigen::Matrix2d& pixel_covariance1,
                                    const Eigen::Matrix2d& pixel_covariance2);

/// A ray from an undistorted pinhole pixel, for callers without a camera model of
/// their own and for tests: direction = R_world_from_camera K^-1 [u v 1]^T, origin
/// the camera centre, and d(direction)/d(u, v) = R K^-1 [:, 0:2].
Ray pinhole_ray(const Eigen::Matrix3d& K, const Eigen::Matrix3d& R_world_from_camera,
                const Eigen::Vector3d& camera_centre, const Eigen::Vector2d& pixel,
                Eigen::Matrix<double, 3, 2>* J_direction_pixel = nullptr);

}  // namespace ekfslam::vision
