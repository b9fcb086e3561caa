#include "ekfslam/vision/triangulation.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <stdexcept>

namespace ekfslam::vision {
namespace {

bool finite(const Eigen::Vector3d& v) { return v.allFinite(); }

}  // namespace

MidpointTriangulation triangulate_midpoint(const Ray& ray1, const Ray& ray2,
                                           const MidpointOptions& options) {
  if (!finite(ray1.origin) || !finite(ray1.direction) || !finite(ray2.origin) ||
      !finite(ray2.direction)) {
    throw std::invalid_argument("triangulate_midpoint: non-finite ray");
  }
  const Eigen::Vector3d& o1 = ray1.origin;
  const Eigen::Vector3d& d1 = ray1.direction;
  const Eigen::Vector3d& o2 = ray2.origin;
  const Eigen::Vector3d& d2 = ray2.direction;
  const double a = d1.squaredNorm();
  const double c = d2.squaredNorm();
  if (!(a > 0.0) || !(c > 0.0)) {
    throw std::invalid_argument("triangulate_midpoint: zero ray direction");
  }
  const Eigen::Vector3d w = o1 - o2;
  const double b = d1.dot(d2);
  const double d = d1.dot(w);
  const double e = d2.dot(w);
  const double denominator = a * c - b * b;

  MidpointTriangulation result;
  // The angle from atan2(|d1 x d2|, d1.d2) keeps its precision near 0 and pi.
  result.ray_angle = std::atan2(d1.cross(d2).norm(), b);
  // sin covers both parallel (0) and anti-parallel (pi) rays.
  result.near_parallel = std::sin(result.ray_angle) < std::sin(options.min_ray_angle);

  // Parallel to rounding: D is then a cancellation residue of size eps * a * c.
  const bool degenerate = denominator <= 64.0 * 2.2e-16 * a * c;
  if (degenerate) {
    result.near_parallel = true;
    result.s = 0.0;
    result.t = e / c;
  } else {
    result.s = (b * e - c * d) / denominator;
    result.t = (a * e - b * d) / denominator;
  }
  const Eigen::Vector3d p1 = o1 + result.s * d1;
  const Eigen::Vector3d p2 = o2 + result.t * d2;
  result.midpoint = 0.5 * (p1 + p2);
  result.segment_length = (p1 - p2).norm();
  result.in_front = result.s > 0.0 && result.t > 0.0;
  if (degenerate) return result;

  // Row-vector partials of the scalars a..e and D with respect to each input.
  using Row = Eigen::RowVector3d;
  struct Partials {
    Row a, b, c, d, e;
  };
  const Row zero = Row::Zero();
  const Partials by_d1{2.0 * d1.transpose(), d2.transpose(), zero, w.transpose(), zero};
  const Partials by_d2{zero, d1.transpose(), 2.0 * d2.transpose(), zero, w.transpose()};
  const Partials by_o1{zero, zero, zero, d1.transpose(), d2.transpose()};
  const Partials by_o2{zero, zero, zero, -d1.transpose(), -d2.transpose()};

  // ds = (dN_s - s dD)/D with N_s = be - cd, likewise t with N_t = ae - bd.
  const auto parameter_rows = [&](const Partials& p, Row& ds, Row& dt) {
    const Row dD = c * p.a + a * p.c - 2.0 * b * p.b;
    const Row dNs = e * p.b + b * p.e - d * p.c - c * p.d;
    const Row dNt = e * p.a + a * p.e - d * p.b - b * p.d;
    ds = (dNs - result.s * dD) / denominator;
    dt = (dNt - result.t * dD) / denominator;
  };
  Row ds;
  Row dt;
  const Eigen::Matrix3d identity = Eigen::Matrix3d::Identity();
  // m = (o1 + s d1 + o2 + t d2) / 2.
  parameter_rows(by_d1, ds, dt);
  result.J_direction1 = 0.5 * (result.s * identity + d1 * ds + d2 * dt);
  parameter_rows(by_d2, ds, dt);
  result.J_direction2 = 0.5 * (result.t * identity + d1 * ds + d2 * dt);
  parameter_rows(by_o1, ds, dt);
  result.J_origin1 = 0.5 * (identity + d1 * ds + d2 * dt);
  parameter_rows(by_o2, ds, dt);
  result.J_origin2 = 0.5 * (identity + d1 * ds + d2 * dt);
  return result;
}

Eigen::Matrix<double, 3, 4> midpoint_pixel_jacobian(
    const MidpointTriangulation& triangulation,
    const Eigen::Matrix<double, 3, 2>& J_direction1_pixel1,
    const Eigen::Matrix<double, 3, 2>& J_direction2_pixel2) {
  Eigen::Matrix<double, 3, 4> jacobian;
  jacobian.leftCols<2>() = triangulation.J_direction1 * J_direction1_pixel1;
  jacobian.rightCols<2>() = triangulation.J_direction2 * J_direction2_pixel2;
  return jacobian;
}

Eigen::Matrix3d midpoint_covariance(const Eigen::Matrix<double, 3, 4>& pixel_jacobian,
                                    const Eigen::Matrix2d& pixel_covariance1,
                                    const Eigen::Matrix2d& pixel_covariance2) {
  const Eigen::Matrix<double, 3, 2> J1 = pixel_jacobian.leftCols<2>();
  const Eigen::Matrix<double, 3, 2> J2 = pixel_jacobian.rightCols<2>();
  return J1 * pixel_covariance1 * J1.transpose() + J2 * pixel_covariance2 * J2.transpose();
}

Ray pinhole_ray(const Eigen::Matrix3d& K, const Eigen::Matrix3d& R_world_from_camera,
                const Eigen::Vector3d& camera_centre, const Eigen::Vector2d& pixel,
                Eigen::Matrix<double, 3, 2>* J_direction_pixel) {
  const Eigen::Matrix3d R_K_inverse = R_world_from_camera * K.inverse();
  Ray ray;
  ray.origin = camera_centre;
  ray.direction = R_K_inverse * Eigen::Vector3d(pixel.x(), pixel.y(), 1.0);
  if (J_direction_pixel != nullptr) *J_direction_pixel = R_K_inverse.leftCols<2>();
  return ray;
}

}  // namespace ekfslam::vision
