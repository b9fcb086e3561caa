#pragma once
// Corner detection: the Harris measure with the two selections compared in the
// swing-angle paper (section III-D-1), and Shi-Tomasi feature windows for the KOALA
// robot (KOALA paper, eqs. 8.8-8.9).
//
//  - Locally Maximal: a pixel is a corner iff its Harris measure is the maximum of
//    its (2W+1)x(2W+1) neighbourhood (W = 4 in the paper, ~600 corners per 512x384
//    frame). No contrast threshold, so the corners follow exposure changes; only a
//    tiny absolute floor rejects flat, noise-only neighbourhoods (see HarrisParams).
//  - Percent Threshold: the traditional selection, measure above 1 % of the image's
//    largest measure (with 3x3 non-maximum suppression so that one corner gives one
//    pixel, as in the detectors the paper compares against).
//  - Shi-Tomasi: min eigenvalue of the window's gradient matrix G above a threshold
//    (eq. 8.9), strongest first, at least `min_distance` pixels apart.

#include <opencv2/core.hpp>
#include <vector>

namespace ekfslam::vision {

/// A detected corner at an integer pixel (x = column, y = row) with its measure.
struct Corner {
  float x = 0.0F;
  float y = 0.0F;
  float response = 0.0F;
};

struct HarrisParams {
  /// Side of the box window over which gradients are summed. Measured on Middlebury
  /// (matcher without the depth-edge test; with it box 3 gives 95.5 / 98.6 / 97.4 %)
  /// (share within 1 px, tsukuba / venus / aloe) and swing_sample (corners per frame):
  /// 3: 92.9 / 96.8 / 95.1 %, ~1 500;  5: 91.3 / 99.6 / 96.3 %, ~1 200;  7: 95.0 /
  /// 99.4 / 95.4 %, ~870, but a box this wide makes each corner's response a plateau
  /// (its maximum placed by noise, +/-3 px); Gaussian integration_sigma = 2 (Schmid et
  /// al. 2000): 92.7 / 99.5 / 96.4 %, ~950. 3 keeps corners where they are.
  int block_size = 3;
  int aperture = 3;  ///< Sobel aperture
  /// > 0: sum the gradient products under a Gaussian of this sigma (px) instead of
  /// the box of block_size (own code; cv::cornerHarris has only the box). One peak
  /// per corner, fewer and stronger corners; off by default (see block_size).
  double integration_sigma = 0.0;
  double k = 0.04;  ///< det(M) - k trace(M)^2
  /// Absolute floor, as the contrast (grey levels) of an ideal right-angle corner
  /// whose Harris measure the floor equals. Harris grows with contrast^4, so a floor
  /// at 4 grey levels is 3·10^-4 of the measure of an ordinary 30-level corner: it
  /// removes the maxima of flat regions with sensor noise (sigma = 1 grey level gives
  /// none, tested) but keeps most corners in a 3x darker shadow.
  double min_corner_contrast = 4.0;
  int border = 8;  ///< no corners closer than this to the image edge
};

/// Harris measure per pixel (CV_32F, same size as `gray`, CV_8U input), from
/// cv::cornerHarris.
cv::Mat harris_response(const cv::Mat& gray, const HarrisParams& params = {});

/// The Harris measure of an ideal right-angle corner of the given contrast under
/// `params` (what min_corner_contrast is converted to).
float harris_floor(const HarrisParams& params);

/// Locally Maximal selection on a response image: pixels equal to the maximum of
/// their (2W+1)^2 neighbourhood (a separable max filter, cv::dilate) and above
/// `floor`, outside `border`. Among equal maxima within one neighbourhood only the
/// first in scan order is kept. Sorted by row, then column.
std::vector<Corner> locally_maximal_corners(const cv::Mat& response, int half_window, float floor,
                                            int border);
/// Harris + Locally Maximal (W = half_window, default 4).
std::vector<Corner> detect_locally_maximal(const cv::Mat& gray, int half_window = 4,
                                           const HarrisParams& params = {});

/// Percent Threshold selection: 3x3 local maxima above fraction * max(response).
std::vector<Corner> percent_threshold_corners(const cv::Mat& response, double fraction, int border);
/// Harris + Percent Threshold (fraction 0.01 = 1 %).
std::vector<Corner> detect_percent_threshold(const cv::Mat& gray, double fraction = 0.01,
                                             const HarrisParams& params = {});

struct ShiTomasiParams {
  int window = 7;  ///< side of the window over which G is summed (eq. 8.8)
  /// lambda of eq. 8.9 as the window mean of the squared gradient, (grey level / px)^2:
  /// 100 asks for gradients of about 10 grey levels per pixel in both directions.
  double min_eigenvalue = 100.0;
  double min_distance = 10.0;  ///< pixels between accepted windows
  int max_count = 0;           ///< 0: no limit
  int border = 8;
};

/// Shi-Tomasi windows: local maxima of min(lambda1, lambda2) above the threshold,
/// greedily accepted strongest first, each at least min_distance from those before.
std::vector<Corner> detect_shi_tomasi(const cv::Mat& gray, const ShiTomasiParams& params = {});

}  // namespace ekfslam::vision
