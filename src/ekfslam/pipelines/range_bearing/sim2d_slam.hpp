#pragma once
// Range-bearing EKF-SLAM run on the 2D simulator, with every figure the ground
// truth allows: pose NEES per step, NIS, final map against the true landmarks.
// Shared by `ekfslam sim2d`, the Monte-Carlo consistency study and the tests.

#include <Eigen/Core>
#include <vector>

#include "ekfslam/eval/consistency.hpp"
#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"
#include "ekfslam/sim/world2d.hpp"

namespace ekfslam::pipelines {

struct LandmarkEstimate {
  LandmarkId id = 0;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();
  Eigen::Vector2d truth = Eigen::Vector2d::Zero();
};

struct Sim2dSlamResult {
  std::vector<double> times;
  std::vector<Eigen::Vector3d> estimated_poses;
  std::vector<Eigen::Vector3d> true_poses;
  std::vector<Eigen::Matrix3d> pose_covariances;
  std::vector<double> pose_nees;      ///< 3 dof, heading error wrapped
  std::vector<double> mean_nis;       ///< mean NIS of the step's accepted readings (NaN if none)
  std::vector<LandmarkEstimate> landmarks;
  long readings = 0, updates = 0, initialized = 0, rejected = 0, outliers = 0;
  double filter_seconds = 0.0;        ///< wall time spent in the filter
};

/// The SLAM configuration whose noise matches the simulator's (a consistent filter).
RangeBearingSlamConfig matched_slam_config(const sim::Sim2dConfig& config);

/// Runs SLAM with known correspondences over a simulation. The filter starts from the
/// true initial pose perturbed by a draw from its prior `initial_sigma` (x, y, theta),
/// so the initial error is consistent with the initial covariance.
Sim2dSlamResult run_sim2d_slam(const sim::Simulation2d& simulation,
                               const RangeBearingSlamConfig& config,
                               const Eigen::Vector3d& initial_sigma = Eigen::Vector3d(0.01, 0.01,
                                                                                      0.002));

/// Monte-Carlo consistency: `runs` simulations with seeds base.seed, base.seed+1, ...
/// The averaged pose NEES per step against its two-sided chi-square band.
struct ConsistencyStudy {
  int runs = 0;
  int steps = 0;
  std::vector<double> average_nees;
  std::vector<double> average_nis;
  eval::ChiSquareBand nees_band;
  eval::BandReport report;
  double mean_ate_rmse = 0.0;
};
ConsistencyStudy run_consistency_study(const sim::Sim2dConfig& base, int runs,
                                       double band_probability = 0.95, int threads = 2);

}  // namespace ekfslam::pipelines
