#pragma once
// Pinhole camera with OpenCV's radial-tangential distortion (k1, k2, p1, p2, k3), the
// model of EuRoC's sensor.yaml ("radial-tangential"), Kalibr's "radtan" and
// cv::projectPoints:
//
//   x = X/Z, y = Y/Z, r² = x² + y²,  radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
//   x_d = x·radial + 2 p1 x y + p2 (r² + 2x²)
//   y_d = y·radial + p1 (r² + 2y²) + 2 p2 x y
//   u = fx x_d + cx,  v = fy y_d + cy
//
// Frames: the camera looks along +Z, X to the right, Y down (OpenCV's convention).
// Pixel (0, 0) is the centre of the top-left pixel.

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace ekfslam::vision {

/// OpenCV's order. All zero: no distortion.
struct RadTanDistortion {
  double k1 = 0.0;
  double k2 = 0.0;
  double p1 = 0.0;
  double p2 = 0.0;
  double k3 = 0.0;

  bool is_zero() const { return k1 == 0.0 && k2 == 0.0 && p1 == 0.0 && p2 == 0.0 && k3 == 0.0; }
};

/// Intrinsics in the order of the 2x9 intrinsics Jacobian:
/// fx, fy, cx, cy, k1, k2, p1, p2, k3.
inline constexpr int kCameraIntrinsicsDim = 9;

class PinholeCamera {
 public:
  PinholeCamera() = default;
  /// Throws std::invalid_argument for non-positive or non-finite focal lengths, a
  /// non-finite centre or distortion, or a non-positive image size.
  PinholeCamera(double fx, double fy, double cx, double cy, int width, int height,
                const RadTanDistortion& distortion = {});

  double fx() const { return fx_; }
  double fy() const { return fy_; }
  double cx() const { return cx_; }
  double cy() const { return cy_; }
  int width() const { return width_; }
  int height() const { return height_; }
  const RadTanDistortion& distortion() const { return distortion_; }
  bool is_distorted() const { return !distortion_.is_zero(); }

  /// K = [fx 0 cx; 0 fy cy; 0 0 1].
  Eigen::Matrix3d camera_matrix() const;
  /// K as a 3x3 CV_64F cv::Mat, and the distortion as a 1x5 CV_64F (k1 k2 p1 p2 k3),
  /// for cv::projectPoints, cv::undistortPoints, cv::stereoRectify.
  cv::Mat cv_camera_matrix() const;
  cv::Mat cv_distortion() const;

  /// Normalised undistorted (x, y) -> normalised distorted (x_d, y_d); optional
  /// Jacobian d(x_d, y_d)/d(x, y).
  Eigen::Vector2d distort(const Eigen::Vector2d& normalized,
                          Eigen::Matrix2d* J_normalized = nullptr) const;
  /// Inverse of distort(): Gauss-Newton on distort() from x_d (converges in a few
  /// iterations for the distortion of real lenses); stops when the step is below
  /// 1e-12 or after `max_iterations`.
  Eigen::Vector2d undistort(const Eigen::Vector2d& distorted_normalized,
                            int max_iterations = 20) const;

  /// Camera-frame point (Z > 0) -> pixel. Optional Jacobians with respect to the
  /// point (2x3) and to the intrinsics fx, fy, cx, cy, k1, k2, p1, p2, k3 (2x9).
  /// Points with Z <= 0 give NaN pixels (callers test is_in_front()).
  Eigen::Vector2d project(
      const Eigen::Vector3d& point_in_camera, Eigen::Matrix<double, 2, 3>* J_point = nullptr,
      Eigen::Matrix<double, 2, kCameraIntrinsicsDim>* J_intrinsics = nullptr) const;
  static bool is_in_front(const Eigen::Vector3d& point_in_camera) {
    return point_in_camera.z() > 0.0;
  }

  /// Pixel -> ray (x, y, 1) in the camera frame, with the distortion removed.
  Eigen::Vector3d unproject(const Eigen::Vector2d& pixel) const;
  /// Pixel -> the pixel an ideal (undistorted) camera with the same K would see.
  Eigen::Vector2d undistort_pixel(const Eigen::Vector2d& pixel) const;

  /// True if the pixel lies at least `border` pixels inside the image.
  bool contains(const Eigen::Vector2d& pixel, double border = 0.0) const;

 private:
  double fx_ = 1.0;
  double fy_ = 1.0;
  double cx_ = 0.0;
  double cy_ = 0.0;
  int width_ = 0;
  int height_ = 0;
  RadTanDistortion distortion_;
};

}  // namespace ekfslam::vision
