#include "ekfslam/vision/stereo_rig.hpp"

#include <fmt/format.h>

#include <Eigen/LU>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace ekfslam::vision {
namespace {

Eigen::Matrix3d to_eigen3(const cv::Mat& m) {
  Eigen::Matrix3d out;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = m.at<double>(r, c);
  }
  return out;
}

cv::Mat to_cv(const Eigen::Matrix3d& m) {
  cv::Mat out(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
  }
  return out;
}

bool close(double a, double b, double tolerance) {
  return std::abs(a - b) <= tolerance * std::max(1.0, std::max(std::abs(a), std::abs(b)));
}

}  // namespace

void RectifiedStereo::validate() const {
  if (!(f > 0.0) || !std::isfinite(f) || !(baseline > 0.0) || !std::isfinite(baseline) ||
      !std::isfinite(cx) || !std::isfinite(cy) || width <= 0 || height <= 0) {
    throw std::invalid_argument(fmt::format(
        "RectifiedStereo: need f > 0, baseline > 0, finite centre and a positive size (f {}, "
        "baseline {}, cx {}, cy {}, {}x{})",
        f, baseline, cx, cy, width, height));
  }
}

PinholeCamera RectifiedStereo::camera() const { return {f, f, cx, cy, width, height}; }

bool StereoRig::is_rectified(double tolerance) const {
  if (left.is_distorted() || right.is_distorted()) return false;
  if (!close(left.fx(), right.fx(), tolerance) || !close(left.fy(), right.fy(), tolerance) ||
      !close(left.fx(), left.fy(), tolerance) || !close(left.cx(), right.cx(), tolerance) ||
      !close(left.cy(), right.cy(), tolerance)) {
    return false;
  }
  if ((R_right_left - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > tolerance) return false;
  const double scale = std::max(1e-12, t_right_left.norm());
  return t_right_left.x() < 0.0 && std::abs(t_right_left.y()) <= tolerance * scale &&
         std::abs(t_right_left.z()) <= tolerance * scale;
}

RectifiedStereo StereoRig::as_rectified() const {
  if (!is_rectified()) {
    throw std::invalid_argument("StereoRig::as_rectified: the rig is not rectified");
  }
  RectifiedStereo out;
  out.f = left.fx();
  out.cx = left.cx();
  out.cy = left.cy();
  out.baseline = -t_right_left.x();
  out.width = left.width();
  out.height = left.height();
  return out;
}

void StereoRig::validate() const {
  if (!R_right_left.allFinite() || !t_right_left.allFinite()) {
    throw std::invalid_argument("StereoRig: non-finite extrinsics");
  }
  const double orthonormality =
      (R_right_left.transpose() * R_right_left - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (orthonormality > 1e-6 || R_right_left.determinant() < 0.0) {
    throw std::invalid_argument(
        fmt::format("StereoRig: R_right_left is not a rotation (|R^T R - I| = {:.3g}, det {:.6f})",
                    orthonormality, R_right_left.determinant()));
  }
  if (!(t_right_left.norm() > 0.0)) {
    throw std::invalid_argument("StereoRig: zero baseline");
  }
  if (left.width() <= 0 || right.width() <= 0) {
    throw std::invalid_argument("StereoRig: cameras without an image size");
  }
}

StereoRectifier::StereoRectifier(const StereoRig& rig, double alpha) : rig_(rig) {
  rig_.validate();
  const cv::Size size(rig.left.width(), rig.left.height());
  const cv::Mat T =
      (cv::Mat_<double>(3, 1) << rig.t_right_left.x(), rig.t_right_left.y(), rig.t_right_left.z());
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(rig.left.cv_camera_matrix(), rig.left.cv_distortion(),
                    rig.right.cv_camera_matrix(), rig.right.cv_distortion(), size,
                    to_cv(rig.R_right_left), T, R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY, alpha,
                    size);
  // A horizontal rig: P2 = [f 0 cx -f·B; 0 f cy 0; 0 0 1 0]. A vertical one (OpenCV
  // puts the baseline in P2(1,3)) is not a scanline stereo pair.
  if (std::abs(P2.at<double>(1, 3)) > 1e-9 * std::abs(P2.at<double>(0, 3)) ||
      !(P2.at<double>(0, 3) < 0.0)) {
    throw std::invalid_argument(
        "StereoRectifier: the right camera is not to the right of the left one (vertical or "
        "swapped rig)");
  }
  R_rect_left_ = to_eigen3(R1);
  R_rect_right_ = to_eigen3(R2);
  rectified_.f = P1.at<double>(0, 0);
  rectified_.cx = P1.at<double>(0, 2);
  rectified_.cy = P1.at<double>(1, 2);
  rectified_.baseline = -P2.at<double>(0, 3) / P2.at<double>(0, 0);
  rectified_.width = size.width;
  rectified_.height = size.height;
  rectified_.validate();
  cv::initUndistortRectifyMap(rig.left.cv_camera_matrix(), rig.left.cv_distortion(), R1, P1, size,
                              CV_32FC1, map_left_x_, map_left_y_);
  cv::initUndistortRectifyMap(rig.right.cv_camera_matrix(), rig.right.cv_distortion(), R2, P2, size,
                              CV_32FC1, map_right_x_, map_right_y_);
}

void StereoRectifier::rectify(const cv::Mat& left_raw, const cv::Mat& right_raw,
                              cv::Mat& left_rectified, cv::Mat& right_rectified) const {
  if (left_raw.cols != rig_.left.width() || left_raw.rows != rig_.left.height() ||
      right_raw.cols != rig_.right.width() || right_raw.rows != rig_.right.height()) {
    throw std::invalid_argument(fmt::format(
        "StereoRectifier::rectify: images {}x{} and {}x{} do not match the calibration {}x{}",
        left_raw.cols, left_raw.rows, right_raw.cols, right_raw.rows, rig_.left.width(),
        rig_.left.height()));
  }
  cv::remap(left_raw, left_rectified, map_left_x_, map_left_y_, cv::INTER_LINEAR);
  cv::remap(right_raw, right_rectified, map_right_x_, map_right_y_, cv::INTER_LINEAR);
}

namespace {

Eigen::Vector2d rectify_pixel(const PinholeCamera& camera, const Eigen::Matrix3d& R_rect,
                              const RectifiedStereo& rectified, const Eigen::Vector2d& pixel) {
  const Eigen::Vector3d ray = R_rect * camera.unproject(pixel);
  return {rectified.f * ray.x() / ray.z() + rectified.cx,
          rectified.f * ray.y() / ray.z() + rectified.cy};
}

}  // namespace

Eigen::Vector2d StereoRectifier::rectify_left_pixel(const Eigen::Vector2d& raw_pixel) const {
  return rectify_pixel(rig_.left, R_rect_left_, rectified_, raw_pixel);
}

Eigen::Vector2d StereoRectifier::rectify_right_pixel(const Eigen::Vector2d& raw_pixel) const {
  return rectify_pixel(rig_.right, R_rect_right_, rectified_, raw_pixel);
}

}  // namespace ekfslam::vision
