#pragma once
// Stereo rigs. A StereoRig is two calibrated cameras and the rigid motion between
// them, as a calibration file gives it; a RectifiedStereo is what the stereo front
// end works on: two identical ideal pinhole cameras side by side (same f, cx, cy,
// rows aligned, right camera at +baseline along the left camera's x axis).
//
// Frames and conventions:
//   p_right = R_right_left · p_left + t_right_left   (left-camera point in the right frame)
//   disparity d = u_left - u_right > 0 for a point in front of a rectified rig.
// For a rectified rig R_right_left = I and t_right_left = (-baseline, 0, 0).

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "ekfslam/vision/pinhole_camera.hpp"

namespace ekfslam::vision {

/// Two ideal, row-aligned cameras sharing f, cx, cy (KITTI's P0/P1, swing_sample,
/// Middlebury, or the output of StereoRectifier).
struct RectifiedStereo {
  double f = 1.0;   ///< focal length, pixels (fx = fy)
  double cx = 0.0;  ///< principal point, pixels
  double cy = 0.0;
  double baseline = 1.0;  ///< metres, > 0: the right camera sits at +baseline along x
  int width = 0;
  int height = 0;

  /// Throws std::invalid_argument unless f, baseline > 0, size > 0, all finite.
  void validate() const;
  /// The left (or right) camera of the rig as an undistorted PinholeCamera.
  PinholeCamera camera() const;
};

struct StereoRig {
  PinholeCamera left;
  PinholeCamera right;
  Eigen::Matrix3d R_right_left = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t_right_left = Eigen::Vector3d::Zero();

  /// True when both cameras are undistorted with equal K and the right camera is the
  /// left shifted along -x only (within `tolerance`, relative): no rectification needed.
  bool is_rectified(double tolerance = 1e-9) const;
  /// The RectifiedStereo of an already rectified rig; throws std::invalid_argument if
  /// !is_rectified().
  RectifiedStereo as_rectified() const;
  /// Throws std::invalid_argument if R is not a rotation or the cameras are invalid.
  void validate() const;
};

/// Stereo rectification through OpenCV: cv::stereoRectify (zero disparity at
/// infinity, CALIB_ZERO_DISPARITY) and cv::initUndistortRectifyMap for both cameras.
class StereoRectifier {
 public:
  /// `alpha` as in cv::stereoRectify: 0 keeps only valid pixels, 1 keeps all source
  /// pixels, -1 OpenCV's default scaling. The rectified images have the size of the
  /// left camera's images.
  explicit StereoRectifier(const StereoRig& rig, double alpha = 0.0);

  const StereoRig& rig() const { return rig_; }
  const RectifiedStereo& rectified() const { return rectified_; }

  /// Rotations from each raw camera frame to its rectified frame (OpenCV's R1, R2):
  /// p_rect_left = R_rect_left · p_left.
  const Eigen::Matrix3d& R_rect_left() const { return R_rect_left_; }
  const Eigen::Matrix3d& R_rect_right() const { return R_rect_right_; }

  /// Remaps raw (distorted) images into the rectified rig (bilinear).
  void rectify(const cv::Mat& left_raw, const cv::Mat& right_raw, cv::Mat& left_rectified,
               cv::Mat& right_rectified) const;

  /// A raw (distorted) pixel of the left / right camera -> its rectified pixel.
  Eigen::Vector2d rectify_left_pixel(const Eigen::Vector2d& raw_pixel) const;
  Eigen::Vector2d rectify_right_pixel(const Eigen::Vector2d& raw_pixel) const;

 private:
  StereoRig rig_;
  RectifiedStereo rectified_;
  Eigen::Matrix3d R_rect_left_ = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d R_rect_right_ = Eigen::Matrix3d::Identity();
  cv::Mat map_left_x_, map_left_y_, map_right_x_, map_right_y_;
};

}  // namespace ekfslam::vision
