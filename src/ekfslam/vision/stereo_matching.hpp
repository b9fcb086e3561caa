#pragma once
// Sparse stereo matching along the scanlines of a rectified pair (swing-angle paper,
// section III-D-2): a 5x5 patch around each corner of the reference image is shifted
// along the same row of the other image over a disparity range and scored by
// normalised cross-correlation; the best match is cross-validated (searching back
// from it must return to the corner); a parabola through the scores at d-1, d, d+1
// gives the sub-pixel disparity. The 3D point follows from eq. (5):
//
//   z = f B / d,   x = (u - u0) z / f,   y = (v - v0) z / f
//
// in the frame of the reference camera (u, v its pixel), with a covariance
// propagated from the pixel and disparity accuracies through the Jacobian of eq. (5).
//
// The paper detects in the right image and matches into the left; Middlebury's
// ground truth belongs to the left image, so the reference side is a parameter.
// Disparity is always d = u_left - u_right > 0.

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <vector>

#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/stereo_rig.hpp"

namespace ekfslam::vision {

enum class StereoSide { kLeft, kRight };

struct StereoMatchParams {
  StereoSide reference = StereoSide::kRight;  ///< the paper's choice
  int half_window = 2;                        ///< 5x5 patches
  int min_disparity = 1;
  int max_disparity = 64;
  /// Reject a best score below this (NCC in [-1, 1]). 0.9: on Middlebury (tsukuba,
  /// venus, aloe) 0.7 -> 0.9 raises the share within 1 px by 1-3 points for ~15 %
  /// fewer matches.
  double min_score = 0.9;
  /// Reject patches whose grey-level standard deviation is below this: NCC of a flat
  /// patch is noise.
  double min_patch_stddev = 2.0;
  /// Left-right cross-validation: searching back from the match must land within
  /// this many pixels of the corner (0: exactly on it).
  int cross_check_tolerance = 0;
  bool cross_check = true;
  /// Uniqueness: reject when another peak of the score curve (a local maximum at
  /// least 2 disparities from the best) comes within this margin of the best score.
  /// Corners on occluding contours see both surfaces in their 5x5 patch and give two
  /// peaks (foreground and background); 0 disables the test.
  double uniqueness_margin = 0.02;
  /// 0: one window centred on the corner (the paper). s > 0: also the eight windows
  /// offset by s pixels (multiple windows), keeping the best score per disparity.
  int window_shift = 0;
  /// Depth-edge test: the 5x5 windows centred `edge_window_shift` px left and right of
  /// the corner (each still holding it) must find their best disparity within
  /// `edge_disparity_tolerance` px of the corner's. A patch on one surface passes
  /// (its neighbours see the same surface); a patch straddling an occluding contour
  /// fails, as one neighbour sees mostly the background and the other the
  /// foreground. Measured on Middlebury (docs/stereo_front_end.md): share within 1 px
  /// tsukuba 92.9 -> 95.5 %, venus 96.8 -> 98.6 %, aloe 95.1 -> 97.4 %, keeping ~90 %
  /// of the matches. 0 disables the test.
  int edge_window_shift = 2;
  double edge_disparity_tolerance = 1.0;
};

/// Why a corner has no (valid) match.
enum class StereoMatchStatus {
  kMatched,
  kOutOfRange,    ///< patch or search range leaves the image
  kFlatPatch,     ///< reference patch below min_patch_stddev
  kLowScore,      ///< best NCC below min_score
  kAtRangeLimit,  ///< best score at the end of the disparity range (no parabola)
  kAmbiguous,     ///< a second peak within uniqueness_margin of the best
  kCrossCheckFailed,
  kDepthEdge,  ///< windows beside the corner disagree on the disparity (edge_window_shift)
};

struct StereoMatch {
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();  ///< corner in the reference image
  double disparity = 0.0;                           ///< sub-pixel, u_left - u_right
  int integer_disparity = 0;
  double score = 0.0;  ///< NCC at the best integer disparity
  StereoMatchStatus status = StereoMatchStatus::kOutOfRange;
  bool ok() const { return status == StereoMatchStatus::kMatched; }
};

/// Matches every corner (pixel coordinates in the reference image) into the other
/// image. `left` and `right` are rectified CV_8U images of equal size. One result
/// per corner, in the same order.
std::vector<StereoMatch> match_stereo(const cv::Mat& left, const cv::Mat& right,
                                      const std::vector<Corner>& corners,
                                      const StereoMatchParams& params = {});

/// Parabola through (−1, s_minus), (0, s_0), (1, s_plus): the offset of its peak,
/// in (−0.5, 0.5) when s_0 is the largest. Returns 0 for a degenerate (flat) triple.
double parabola_peak_offset(double s_minus, double s_0, double s_plus);

/// Accuracy of the image measurements behind a 3D point.
struct StereoNoise {
  double pixel_sigma = 0.3;      ///< corner position, px (integer corners: 1/sqrt(12))
  double disparity_sigma = 0.2;  ///< px; the paper assumes +/-0.2 px
};

struct StereoPoint {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  ///< reference-camera frame, metres
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
};

/// Eq. (5) with Jacobian d(x, y, z)/d(u, v, d). Throws std::invalid_argument for d <= 0.
Eigen::Vector3d triangulate_rectified(const RectifiedStereo& rig, double u, double v,
                                      double disparity, Eigen::Matrix3d* J_uvd = nullptr);

/// Position and covariance J diag(s_u^2, s_v^2, s_d^2) J^T.
StereoPoint stereo_point(const RectifiedStereo& rig, double u, double v, double disparity,
                         const StereoNoise& noise = {});

/// Pixel (u, v) and disparity of a reference-camera point (inverse of eq. 5).
Eigen::Vector3d project_rectified(const RectifiedStereo& rig, const Eigen::Vector3d& point);

}  // namespace ekfslam::vision
