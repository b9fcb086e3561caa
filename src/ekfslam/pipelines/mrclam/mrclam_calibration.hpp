#pragma once
// The MRCLAM sensor and odometry models, calibrated from data with ground truth.
//
// What the data show (Dataset6, all five robots; see docs in the test and report):
//  * Range: the camera's range error is mostly SYSTEMATIC. Relative to the true
//    range it is about +3 % on the optical axis and falls to about -10 % at the edge
//    of the +-35 deg field of view, a quadratic in the bearing (the range is computed
//    from the barcode's apparent size; off axis it shrinks). A fit
//        r_measured = c0 + r (1 + c1 + c2 b^2)
//    removes it; what is left grows linearly with range, with a few % of outliers.
//  * Bearing: precise (~0.3 deg) with a small bias that bends at the image edges
//    (b_measured = b + beta0 + beta2 b^2).
//  * Odometry: the logged (v, omega) lead the Vicon motion by ~0.15-0.2 s and both
//    read ~5-8 % high. Their errors grow with the motion (Thrun's alpha model):
//        q_v     = qv0 + qvv v^2 + qvw omega^2   (variance density, (m/s)^2 s)
//        q_omega = qw0 + qwv v^2 + qww omega^2   ((rad/s)^2 s)
//    so a robot standing still does not inflate its covariance.
// To evaluate robot K honestly the apps calibrate on the *other* robots (leave one
// out): no figure of robot K's run is fitted on robot K's ground truth.

#include <Eigen/Core>
#include <vector>

#include "ekfslam/io/mrclam.hpp"

namespace ekfslam::pipelines {

struct MrclamNoiseModel {
  // ---- Camera ----
  /// r_measured = range_bias0 + r (1 + range_scale + range_bearing_coeff b^2).
  double range_bias0 = 0.0;
  double range_scale = 0.0;
  double range_bearing_coeff = 0.0;
  /// sigma(r) = range_sigma0 + range_sigma_slope * r, of the corrected range.
  double range_sigma0 = 0.02;
  double range_sigma_slope = 0.03;
  /// b_measured = b + bearing_bias0 + bearing_bias2 b^2.
  double bearing_bias0 = 0.0;
  double bearing_bias2 = 0.0;
  double bearing_sigma = 0.01;  ///< rad
  /// Spread of the per-camera range scale error and bearing bias across the
  /// calibration robots (with a floor): the prior of their online estimate.
  double camera_scale_sigma = 0.02;
  double camera_bearing_bias_sigma = 0.01;  ///< rad
  /// Correlation of the normalised errors of successive readings of one landmark
  /// (less than a second apart): the camera's errors are far from white (they follow
  /// the slowly changing geometry), so successive readings carry less than
  /// independent information.
  double range_error_correlation = 0.0;
  double bearing_error_correlation = 0.0;
  /// Fraction of readings more than 5 robust sigmas off (outliers), for reporting.
  double outlier_fraction = 0.0;
  std::size_t sightings_used = 0;

  // ---- Odometry ----
  /// Seconds by which the logged odometry leads the motion: a reading stamped t acts
  /// from t + latency.
  double odometry_latency = 0.0;
  double speed_scale = 1.0;      ///< true v = speed_scale * logged v
  double turn_rate_scale = 1.0;  ///< true omega = turn_rate_scale * logged omega
  // Variance densities of the (scaled) velocity errors, alpha model.
  double speed_noise_floor = 1e-4;      ///< (m/s)^2 s
  double speed_noise_per_v2 = 0.0;      ///< s (times v^2)
  double speed_noise_per_w2 = 0.0;      ///< m^2 s (times omega^2)
  double turn_noise_floor = 1e-3;       ///< (rad/s)^2 s
  double turn_noise_per_v2 = 0.0;       ///< s/m^2 (times v^2)
  double turn_noise_per_w2 = 0.0;       ///< s (times omega^2)
  /// Window (s) over which the odometry densities were fitted.
  double odometry_window = 0.0;

  double range_sigma(double range) const { return range_sigma0 + range_sigma_slope * range; }
  /// Noise covariance of one corrected reading z = (range, bearing).
  Eigen::Matrix2d reading_covariance(const Eigen::Vector2d& z) const {
    const double sr = range_sigma(z.x());
    return Eigen::Vector2d(sr * sr, bearing_sigma * bearing_sigma).asDiagonal();
  }
  /// The range a reading (range, bearing) stands for, with the systematic error removed.
  double corrected_range(double range, double bearing) const {
    return (range - range_bias0) / (1.0 + range_scale + range_bearing_coeff * bearing * bearing);
  }
  double corrected_bearing(double bearing) const {
    return bearing - bearing_bias0 - bearing_bias2 * bearing * bearing;
  }
  /// (v, omega) the robot actually drives for a logged reading.
  Eigen::Vector2d corrected_odometry(const Eigen::Vector2d& logged) const {
    return {speed_scale * logged.x(), turn_rate_scale * logged.y()};
  }
  /// Variance densities (q_v, q_omega) for a corrected (v, omega).
  Eigen::Vector2d odometry_noise_density(const Eigen::Vector2d& velocity) const {
    const double v2 = velocity.x() * velocity.x(), w2 = velocity.y() * velocity.y();
    return {speed_noise_floor + speed_noise_per_v2 * v2 + speed_noise_per_w2 * w2,
            turn_noise_floor + turn_noise_per_v2 * v2 + turn_noise_per_w2 * w2};
  }
};

/// What to fit. The defaults are the model the pipeline uses; switching parts off
/// reproduces the simpler models for comparison (the test and the report do).
struct MrclamCalibrationOptions {
  bool fit_range_bearing_coeff = true;  ///< off: range bias linear in the range only
  bool fit_bearing_bias = true;
  bool fit_latency = true;
  bool fit_odometry_scale = true;
  bool motion_dependent_odometry_noise = true;  ///< off: constant densities
  /// s; errors are correlated over seconds, so a window of several seconds captures
  /// the drift the filter must allow for (2 s measured slightly over-confident).
  double odometry_window = 5.0;
  /// Floors of the per-camera spreads (the online calibration's prior).
  double camera_scale_sigma_floor = 0.01;
  double camera_bearing_bias_sigma_floor = 0.005;  ///< rad
};

/// Fits the model on the given robots of a data set (1-based ids). Robust: IRLS
/// (Huber) for the biases, medians and MADs per range bin for the noise.
/// Throws std::invalid_argument if the robots give too few sightings.
MrclamNoiseModel calibrate_mrclam_noise(const MrclamDataset& dataset, const std::vector<int>& robots,
                                        const MrclamCalibrationOptions& options = {});

/// The robots 1..5 other than `robot`: the leave-one-out calibration set.
std::vector<int> mrclam_other_robots(int robot);

}  // namespace ekfslam::pipelines
