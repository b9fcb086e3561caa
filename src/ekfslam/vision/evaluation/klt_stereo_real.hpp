#pragma once
// The KOALA front end (Shi-Tomasi windows, affine KLT for the left-right
// correspondence and over time, midpoint of closest approach) measured on real
// stereo images, issue 6:
//
// * EuRoC V1_01 (the MAV nearly still for the 40 shared frames): windows chosen in
//   the first raw left image are tracked into every later left image (from the
//   first image, so nothing drifts) and, in each frame, into the right image;
//   the pair of unrectified rays is triangulated by the midpoint of closest
//   approach and moved into the Vicon world frame. Each landmark's spread over
//   the frames is compared with the covariance the pixel noise model predicts
//   (midpoint_covariance): if the model is right the normalised squared spread
//   (NEES about the landmark's own mean, corrected by n/(n-1)) averages 3.
// * KITTI city (real driving, rectified, 1242x375): how many windows chosen in the
//   first frame survive 10 and 49 frame-to-frame KLT steps (a step fails on the
//   tracker's own checks or a forward-backward round trip above the bound), and,
//   for the left-right correspondence in every frame, the share of windows whose
//   right-to-left round trip passes the cross-check and, among those, the share
//   on the epipolar line (|row difference| < 1 px: the images are rectified, so
//   this is ground truth for the correspondence's row). Our tracker and
//   cv::calcOpticalFlowPyrLK work on the same windows with the same window size,
//   pyramid and stopping rule.

#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

#include "ekfslam/io/euroc.hpp"
#include "ekfslam/vision/corners.hpp"
#include "ekfslam/vision/evaluation/stereo_evaluation.hpp"
#include "ekfslam/vision/klt.hpp"

namespace ekfslam::vision {

struct RealKltOptions {
  ShiTomasiParams windows{7, 100.0, 10.0, 300, 8};
  /// Ours: pyramidal translation then affine refinement, photometric gain and bias,
  /// dissimilarity check, translation kept where the affine fit runs away; the
  /// forward-backward check is switched on by each measurement.
  KltOptions klt = [] {
    KltOptions options;
    options.affine_fallback = true;
    return options;
  }();
  /// Round-trip bound of the cross-check and of each temporal step (px).
  double round_trip_px = 0.5;
  /// Noise model of one KLT position (px, per axis) behind the predicted covariance.
  /// 0.1 px: what the spread on EuRoC measures (see docs/koala_stereo_klt.md).
  double pixel_sigma = 0.1;
  /// Landmarks triangulated in fewer frames are left out of the spread figures.
  int min_frames = 20;
};

struct TriangulationSpreadFigures {
  int frames = 0;
  int windows = 0;
  int landmarks = 0;                 ///< triangulated in >= min_frames frames
  double median_frames_per_landmark = 0.0;
  double median_depth_m = 0.0;
  /// Sample standard deviation along the predicted covariance's major (depth) axis
  /// and across it, as medians over the landmarks, and what the model predicts there.
  double median_spread_depth_mm = 0.0;
  double median_predicted_depth_mm = 0.0;
  double median_spread_lateral_mm = 0.0;
  double median_predicted_lateral_mm = 0.0;
  /// Mean over all landmark-frames of the NEES about the landmark's mean, x n/(n-1).
  double nees_mean = 0.0;
  /// The pixel sigma that would make nees_mean = 3 (NEES scales with 1/sigma^2).
  double fitted_pixel_sigma = 0.0;
  double model_pixel_sigma = 0.0;
  /// The pixel sigmas that would make the predicted spread along depth and across
  /// it equal the measured medians (each scales linearly with the pixel sigma).
  double fitted_pixel_sigma_depth = 0.0;
  double fitted_pixel_sigma_lateral = 0.0;
  /// Median length of the rays' common perpendicular (mm): how nearly they meet.
  double median_segment_mm = 0.0;
};

/// Throws std::runtime_error without ground truth or with fewer than 3 frames.
TriangulationSpreadFigures euroc_triangulation_spread(const EurocStereoSequence& sequence,
                                                      const RealKltOptions& options = {});

struct TrackerSurvivalFigures {
  std::string tracker;
  int windows = 0;            ///< chosen in the first left image
  double survival_10 = 0.0;   ///< share still tracked after 10 steps
  double survival_last = 0.0; ///< ... after frame_count - 1 steps
  int last_step = 0;
  int stereo_windows = 0;     ///< windows tried left -> right over all frames
  double cross_check_pass = 0.0;    ///< share that passes the right -> left round trip
  double epipolar_share = 0.0;      ///< of those, share with |row difference| < 1 px
  double median_row_error_px = 0.0; ///< of those
  /// Why left-right correspondences failed (our tracker's TrackStatus names; OpenCV's
  /// failures are "lost" or "round trip").
  std::map<std::string, int> stereo_failures;
};

/// Our tracker first, then OpenCV's. Throws std::runtime_error for fewer than 11
/// frames.
std::vector<TrackerSurvivalFigures> track_survival(const StereoSequence& sequence,
                                                   const RealKltOptions& options = {});

}  // namespace ekfslam::vision
