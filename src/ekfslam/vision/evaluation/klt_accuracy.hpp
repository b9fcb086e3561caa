#pragma once
// KLT accuracy on real images with known motion: synthetic affine warps of real
// frames (exact ground truth) and the graffiti pair with its ground-truth
// homography. Our affine tracker, our translation-only tracker and
// cv::calcOpticalFlowPyrLK track the same Shi-Tomasi points with the same window,
// pyramid levels and stopping rule; the figures are the median and 90th percentile
// of the distance to the true position, and the share of tracks each tracker drops.
//
// Ground truth warps are computed here, not by cv::warpAffine: OpenCV's warps
// quantise sub-pixel positions to 1/32 px (INTER_BITS = 5), an error of up to
// 0.022 px that would swamp the 0.05 px being measured. The source is smoothed
// lightly (a camera's blur, default sigma 0.7 px) so that the bicubic resampling of
// the warped copy is close to exact.

#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "ekfslam/vision/klt.hpp"

namespace ekfslam::vision {

/// x' = A x + t in pixel coordinates.
struct AffineWarp {
  std::string name;
  Eigen::Matrix2d A = Eigen::Matrix2d::Identity();
  Eigen::Vector2d t = Eigen::Vector2d::Zero();

  /// Rotation (degrees), scale and shear (x += shear * y) about `centre`, then a shift.
  static AffineWarp about(const std::string& name, const Eigen::Vector2d& centre,
                          double rotation_deg, double scale, double shear,
                          const Eigen::Vector2d& shift);
  Eigen::Vector2d apply(const Eigen::Vector2d& x) const { return A * x + t; }
};

/// image'(x') = image(A^-1 (x' - t)) by bicubic interpolation (Keys, a = -0.5) at
/// exact coordinates, borders replicated. CV_8UC1 in, CV_8UC1 out (rounded).
cv::Mat warp_affine_exact(const cv::Mat& grey, const AffineWarp& warp);

struct KltAccuracyOptions {
  KltOptions klt;        // window, levels, iterations shared by all trackers
  int max_points = 300;  // cv::goodFeaturesToTrack
  double quality_level = 0.01;
  double min_distance = 10.0;
  double pre_blur_sigma = 0.7;  // smoothing of the source before warping (px)
  double noise_sigma = 0.0;     // Gaussian noise added to both images (grey levels)
  unsigned seed = 1;
  /// Points whose true position is closer than this to the border are left out.
  int border_margin = 24;
};

struct TrackerFigures {
  std::string tracker;
  int points = 0;
  int tracked = 0;
  int dropped_dissimilar = 0;  // by the dissimilarity check
  int lost_other = 0;          // out of image, low texture, diverged
  double median_error = 0.0;   // px, over the tracks it kept
  double p90_error = 0.0;
  double gross_share = 0.0;           // kept tracks more than 1 px off
  double median_dissimilarity = 0.0;  // ours: over the tracks that got one (NaN for OpenCV)
  double cpu_ms = 0.0;                // tracking only (pyramids included for ours)

  double share_dropped() const {
    return points > 0 ? static_cast<double>(dropped_dissimilar) / points : 0.0;
  }
};

struct KltScenario {
  std::string image;
  std::string motion;
  std::string initialisation;
  int points = 0;
  std::vector<TrackerFigures> trackers;  // affine, translation, opencv
  /// Median over the points all three trackers kept (a like-for-like comparison).
  std::vector<double> common_median_error;
  int common_points = 0;
};

/// The three trackers on `grey` and its exact warp.
KltScenario evaluate_klt_on_warp(const cv::Mat& grey, const std::string& image_name,
                                 const AffineWarp& warp, const KltAccuracyOptions& options);

/// The three trackers on a real pair related by a homography (first -> second),
/// started from the true positions displaced by up to `perturbation_px` in x and y
/// (uniform, seeded). With `initial_affine_from_homography` our affine tracker also
/// starts from the homography's local affine map (its Jacobian at each point).
KltScenario evaluate_klt_on_homography(const cv::Mat& first, const cv::Mat& second,
                                       const std::string& image_name, const Eigen::Matrix3d& H,
                                       double perturbation_px, bool initial_affine_from_homography,
                                       const KltAccuracyOptions& options);

struct KltAccuracyReport {
  std::vector<KltScenario> scenarios;
  /// Medians over the synthetic-warp scenarios, per tracker (affine, translation,
  /// opencv): the median of the per-scenario medians.
  std::vector<double> synthetic_median_of_medians;
  double worst_synthetic_affine_median = 0.0;
};

/// The standard set from the shared data sets folder: five real frames
/// (opencv_samples rubberwhale, basketball, graffiti, box_in_scene; EuRoC cam0)
/// under four warps (rotation, scale, shear, all together, each with a few px of
/// translation), and graffiti 1 -> 3 from identity and from the perturbed
/// homography. Throws std::runtime_error naming a missing file.
KltAccuracyReport evaluate_klt_accuracy(const std::string& datasets_dir,
                                        const KltAccuracyOptions& options = {});

/// The report as a printable section (one line per scenario and tracker).
std::string format_klt_accuracy(const KltAccuracyReport& report);

/// The report as JSON (every figure printed), e.g. for a summary file.
nlohmann::json klt_accuracy_to_json(const KltAccuracyReport& report);

}  // namespace ekfslam::vision
