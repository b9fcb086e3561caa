#pragma once
// The MRCLAM sensor and odometry models, calibrated from data with ground truth.
//
// The camera's range error grows with distance and carries a small bias; bearings
// are precise (~0.5 deg). Odometry (v, omega) at ~67 Hz has white-ish errors. The
// calibration compares readings with what the Vicon poses and the surveyed landmarks
// predict, and odometry with Vicon-derived velocities. To evaluate robot K honestly
// the apps calibrate on the *other* robots (leave one out): no figure of robot K's
// run is fitted on robot K's ground truth.

#include <Eigen/Core>
#include <vector>

#include "ekfslam/io/mrclam.hpp"

namespace ekfslam::pipelines {

struct MrclamNoiseModel {
  // Range: corrected range = r - (bias0 + bias_slope * r); sigma(r) = sigma0 + sigma_slope * r.
  double range_bias0 = 0.0;
  double range_bias_slope = 0.0;
  double range_sigma0 = 0.02;
  double range_sigma_slope = 0.03;
  double bearing_sigma = 0.01;  ///< rad
  /// Fraction of readings more than 5 robust sigmas off (outliers), for reporting.
  double outlier_fraction = 0.0;
  // Odometry: white velocity errors with these densities (variance per second):
  // a reading held over dt adds a (v, omega) error of variance density / dt.
  double speed_noise_density = 1e-4;      ///< (m/s)^2 s
  double turn_rate_noise_density = 1e-3;  ///< (rad/s)^2 s
  std::size_t sightings_used = 0;

  double range_sigma(double range) const { return range_sigma0 + range_sigma_slope * range; }
  double corrected_range(double range) const {
    return range - (range_bias0 + range_bias_slope * range);
  }
};

/// Fits the model on the given robots of a data set (1-based ids). Robust: medians
/// and MADs per range bin, then least squares through the bins.
/// Throws std::invalid_argument if the robots give too few sightings.
MrclamNoiseModel calibrate_mrclam_noise(const MrclamDataset& dataset, const std::vector<int>& robots);

}  // namespace ekfslam::pipelines
