#include "ekfslam/vision/pinhole_camera.hpp"

#include <fmt/format.h>

#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace ekfslam::vision {

PinholeCamera::PinholeCamera(double fx, double fy, double cx, double cy, int width, int height,
                             const RadTanDistortion& distortion)
    : fx_(fx), fy_(fy), cx_(cx), cy_(cy), width_(width), height_(height), distortion_(distortion) {
  if (!(fx > 0.0) || !(fy > 0.0) || !std::isfinite(fx) || !std::isfinite(fy)) {
    throw std::invalid_argument(fmt::format(
        "PinholeCamera: focal lengths must be positive and finite (fx {}, fy {})", fx, fy));
  }
  if (!std::isfinite(cx) || !std::isfinite(cy)) {
    throw std::invalid_argument("PinholeCamera: principal point must be finite");
  }
  const RadTanDistortion& d = distortion;
  if (!std::isfinite(d.k1) || !std::isfinite(d.k2) || !std::isfinite(d.p1) ||
      !std::isfinite(d.p2) || !std::isfinite(d.k3)) {
    throw std::invalid_argument("PinholeCamera: distortion coefficients must be finite");
  }
  if (width <= 0 || height <= 0) {
    throw std::invalid_argument(
        fmt::format("PinholeCamera: image size must be positive ({}x{})", width, height));
  }
}

Eigen::Matrix3d PinholeCamera::camera_matrix() const {
  Eigen::Matrix3d K;
  K << fx_, 0.0, cx_, 0.0, fy_, cy_, 0.0, 0.0, 1.0;
  return K;
}

cv::Mat PinholeCamera::cv_camera_matrix() const {
  return (cv::Mat_<double>(3, 3) << fx_, 0.0, cx_, 0.0, fy_, cy_, 0.0, 0.0, 1.0);
}

cv::Mat PinholeCamera::cv_distortion() const {
  const RadTanDistortion& d = distortion_;
  return (cv::Mat_<double>(1, 5) << d.k1, d.k2, d.p1, d.p2, d.k3);
}

Eigen::Vector2d PinholeCamera::distort(const Eigen::Vector2d& normalized,
                                       Eigen::Matrix2d* J_normalized) const {
  const RadTanDistortion& d = distortion_;
  const double x = normalized.x();
  const double y = normalized.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  const Eigen::Vector2d distorted(x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x),
                                  y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y);
  if (J_normalized != nullptr) {
    // d(radial)/d(r2), and d(r2)/dx = 2x, d(r2)/dy = 2y.
    const double dradial_dr2 = d.k1 + r2 * (2.0 * d.k2 + 3.0 * d.k3 * r2);
    const double dradial_dx = dradial_dr2 * 2.0 * x;
    const double dradial_dy = dradial_dr2 * 2.0 * y;
    (*J_normalized)(0, 0) = radial + x * dradial_dx + 2.0 * d.p1 * y + 6.0 * d.p2 * x;
    (*J_normalized)(0, 1) = x * dradial_dy + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
    (*J_normalized)(1, 0) = y * dradial_dx + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
    (*J_normalized)(1, 1) = radial + y * dradial_dy + 6.0 * d.p1 * y + 2.0 * d.p2 * x;
  }
  return distorted;
}

Eigen::Vector2d PinholeCamera::undistort(const Eigen::Vector2d& distorted_normalized,
                                         int max_iterations) const {
  if (!is_distorted()) return distorted_normalized;
  // Gauss-Newton (Newton, the system is square) on distort(p) = p_d from p = p_d.
  Eigen::Vector2d point = distorted_normalized;
  for (int iteration = 0; iteration < max_iterations; ++iteration) {
    Eigen::Matrix2d J;
    const Eigen::Vector2d residual = distort(point, &J) - distorted_normalized;
    const Eigen::Vector2d step = J.partialPivLu().solve(residual);
    if (!step.allFinite()) break;
    point -= step;
    if (step.squaredNorm() < 1e-24) break;
  }
  return point;
}

Eigen::Vector2d PinholeCamera::project(
    const Eigen::Vector3d& point_in_camera, Eigen::Matrix<double, 2, 3>* J_point,
    Eigen::Matrix<double, 2, kCameraIntrinsicsDim>* J_intrinsics) const {
  const double z = point_in_camera.z();
  if (!(z > 0.0)) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    if (J_point != nullptr) J_point->setConstant(nan);
    if (J_intrinsics != nullptr) J_intrinsics->setConstant(nan);
    return {nan, nan};
  }
  const double inv_z = 1.0 / z;
  const Eigen::Vector2d normalized(point_in_camera.x() * inv_z, point_in_camera.y() * inv_z);
  Eigen::Matrix2d J_distort;
  const Eigen::Vector2d distorted = distort(normalized, &J_distort);
  const Eigen::Vector2d pixel(fx_ * distorted.x() + cx_, fy_ * distorted.y() + cy_);
  if (J_point != nullptr) {
    // d(normalized)/d(point) = [1/z 0 -x/z; 0 1/z -y/z].
    Eigen::Matrix<double, 2, 3> J_normalized_point;
    J_normalized_point << inv_z, 0.0, -normalized.x() * inv_z, 0.0, inv_z, -normalized.y() * inv_z;
    const Eigen::Matrix2d focal = Eigen::Vector2d(fx_, fy_).asDiagonal();
    *J_point = focal * J_distort * J_normalized_point;
  }
  if (J_intrinsics != nullptr) {
    const double x = normalized.x();
    const double y = normalized.y();
    const double r2 = x * x + y * y;
    J_intrinsics->setZero();
    (*J_intrinsics)(0, 0) = distorted.x();
    (*J_intrinsics)(1, 1) = distorted.y();
    (*J_intrinsics)(0, 2) = 1.0;
    (*J_intrinsics)(1, 3) = 1.0;
    // k1, k2, k3 scale the radial term; p1, p2 the tangential terms.
    const double r4 = r2 * r2;
    const double r6 = r4 * r2;
    (*J_intrinsics)(0, 4) = fx_ * x * r2;
    (*J_intrinsics)(1, 4) = fy_ * y * r2;
    (*J_intrinsics)(0, 5) = fx_ * x * r4;
    (*J_intrinsics)(1, 5) = fy_ * y * r4;
    (*J_intrinsics)(0, 6) = fx_ * 2.0 * x * y;
    (*J_intrinsics)(1, 6) = fy_ * (r2 + 2.0 * y * y);
    (*J_intrinsics)(0, 7) = fx_ * (r2 + 2.0 * x * x);
    (*J_intrinsics)(1, 7) = fy_ * 2.0 * x * y;
    (*J_intrinsics)(0, 8) = fx_ * x * r6;
    (*J_intrinsics)(1, 8) = fy_ * y * r6;
  }
  return pixel;
}

Eigen::Vector3d PinholeCamera::unproject(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d distorted((pixel.x() - cx_) / fx_, (pixel.y() - cy_) / fy_);
  const Eigen::Vector2d normalized = undistort(distorted);
  return {normalized.x(), normalized.y(), 1.0};
}

Eigen::Vector2d PinholeCamera::undistort_pixel(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector3d ray = unproject(pixel);
  return {fx_ * ray.x() + cx_, fy_ * ray.y() + cy_};
}

bool PinholeCamera::contains(const Eigen::Vector2d& pixel, double border) const {
  return pixel.x() >= border && pixel.y() >= border && pixel.x() <= width_ - 1 - border &&
         pixel.y() <= height_ - 1 - border;
}

}  // namespace ekfslam::vision
