#pragma once
// Evaluation of a Victoria Park run against its GPS: the filter's positions at the GPS
// fixes, SE(2)-aligned onto them (the filter starts at the origin with heading 0).
//
// The GPS unit was failing (original_mat/info.txt: "it is possible to see jumps and
// regions without gps data"). Besides metre-level noise it has gross jumps: at
// 1244.25 s one fix lies 141 m from the fix before it (2.2 s earlier) and 125 m from
// the next (4.4 s later), i.e. the car would have driven at 64 m/s and back, ten times
// its top speed of 6.6 m/s. Such fixes are flagged and left out of the headline figure
// (and of the alignment); the figure over every fix is reported beside it.

#include <Eigen/Core>
#include <vector>

#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/eval/trajectory_metrics.hpp"

namespace ekfslam::pipelines {

struct GpsJumpOptions {
  /// A fix is a gross jump if it lies farther than slack + factor * top_speed * dt from
  /// both its neighbouring fixes (dt the time to each): no motion of the car explains it.
  double top_speed = 6.628;  ///< m/s, the largest encoder speed in the data set
  double speed_factor = 2.0;
  double slack = 10.0;  ///< m, several times the GPS noise
};

/// Flags (1) the fixes that jump away from both neighbours (see GpsJumpOptions).
std::vector<char> flag_gps_jumps(const std::vector<double>& times,
                                 const std::vector<Eigen::Vector2d>& positions,
                                 const GpsJumpOptions& options = {});

struct GpsEvaluation {
  std::vector<char> jump;  ///< per fix: flagged as a gross jump
  std::size_t jumps = 0;
  Alignment alignment;         ///< SE(2), estimate -> GPS, fitted on the kept fixes
  std::vector<double> errors;  ///< per fix (every fix), after `alignment`
  ErrorStatistics kept;        ///< over the fixes not flagged: the headline figure
  ErrorStatistics all;         ///< over every fix, with the alignment fitted on every fix
};

/// `estimate[k]` is the filter's position at GPS fix k. Needs 3 fixes or more.
GpsEvaluation evaluate_against_gps(const std::vector<double>& times,
                                   const std::vector<Eigen::Vector2d>& gps,
                                   const std::vector<Eigen::Vector2d>& estimate,
                                   const GpsJumpOptions& options = {});

}  // namespace ekfslam::pipelines
