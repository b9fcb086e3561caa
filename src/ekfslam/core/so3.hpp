#pragma once
// SO(3) helpers on rotation vectors (axis * angle, radians), the parameterisation
// the swing-angle paper uses for the camera frame: C = e^{r x}.
//
// Conventions (as in Sophus / Barfoot / Sola et al.):
//   exp(r + d) ~= exp(r) exp(J_r(r) d)       (right Jacobian)
//   exp(r + d) ~= exp(J_l(r) d) exp(r)       (left Jacobian), J_l(r) = J_r(-r) = exp(r) J_r(r)
// Every function is stable at and near angle 0 (series forms); log is also stable
// near angle pi. The Jacobian inverses are singular at |r| = 2 pi (a full turn) and
// are only meant for |r| < 2 pi; log always returns |r| <= pi.

#include <Eigen/Core>

namespace ekfslam::so3 {

/// The skew-symmetric matrix with hat(v) * w == v.cross(w).
Eigen::Matrix3d hat(const Eigen::Vector3d& v);

/// Inverse of hat: the vector of the skew-symmetric part of m, i.e. vee((m - m^T) / 2).
Eigen::Vector3d vee(const Eigen::Matrix3d& m);

/// Rodrigues' formula: the rotation matrix e^{r x}.
Eigen::Matrix3d exp(const Eigen::Vector3d& rotation_vector);

/// The principal rotation vector of R (angle in [0, pi]). R must be a rotation
/// matrix (orthonormal, det +1); near-orthonormal input is tolerated. At exactly pi
/// either of the two equivalent vectors +-pi*n may be returned.
Eigen::Vector3d log(const Eigen::Matrix3d& rotation);

/// Right Jacobian J_r(r): exp(r + d) ~= exp(r) exp(J_r(r) d).
Eigen::Matrix3d right_jacobian(const Eigen::Vector3d& rotation_vector);
/// Inverse of the right Jacobian (valid for |r| < 2 pi).
Eigen::Matrix3d right_jacobian_inverse(const Eigen::Vector3d& rotation_vector);
/// Left Jacobian J_l(r) = J_r(-r): exp(r + d) ~= exp(J_l(r) d) exp(r).
Eigen::Matrix3d left_jacobian(const Eigen::Vector3d& rotation_vector);
/// Inverse of the left Jacobian (valid for |r| < 2 pi).
Eigen::Matrix3d left_jacobian_inverse(const Eigen::Vector3d& rotation_vector);

/// d(exp(r) p)/dr = -exp(r) hat(p) J_r(r), the 3x3 derivative of a rotated point
/// with respect to the rotation vector.
Eigen::Matrix3d exp_times_point_jacobian(const Eigen::Vector3d& rotation_vector,
                                         const Eigen::Vector3d& point);

}  // namespace ekfslam::so3
