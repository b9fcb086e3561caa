#pragma once
// EKF-SLAM on UTIAS MRCLAM (Leung et al. 2011): one robot's odometry (v, omega) at
// ~67 Hz and its camera's range-bearing sightings of 15 barcoded landmarks, with
// Vicon ground truth. Odometry and sightings arrive asynchronously: the filter
// integrates the last odometry command up to each event's time.

#include <Eigen/Core>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "ekfslam/io/mrclam.hpp"
#include "ekfslam/pipelines/mrclam/mrclam_calibration.hpp"
#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"

namespace ekfslam::pipelines {

enum class MrclamAssociation { kKnown, kNearestNeighbour, kJcbb };
MrclamAssociation parse_mrclam_association(const std::string& name);
std::string to_string(MrclamAssociation association);

struct MrclamSlamOptions {
  MrclamNoiseModel noise;
  MrclamAssociation association = MrclamAssociation::kKnown;
  /// Individual-compatibility gate; readings beyond it are rejected as outliers.
  double gate_probability = 0.999;
  /// The record keeps one pose per this many seconds (and one at every scan).
  double record_interval = 0.05;
  /// Called every ~5 % of the events with the fraction done (for progress output).
  std::function<void(double)> progress;
};

struct MrclamLandmarkEstimate {
  LandmarkId id = 0;
  int subject = 0;  ///< the barcode subject it stands for (majority of its readings)
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();
  bool has_truth = false;
  Eigen::Vector2d truth = Eigen::Vector2d::Zero();
};

struct MrclamSlamResult {
  int robot = 0;
  std::vector<double> times;
  std::vector<Eigen::Vector3d> poses;
  std::vector<Eigen::Matrix3d> covariances;
  // Ground truth at the recorded times, where the Vicon has it.
  std::vector<double> truth_times;
  std::vector<Eigen::Vector3d> truth_poses;
  std::vector<double> nees;               ///< pose NEES at those times (3 dof)
  std::vector<MrclamLandmarkEstimate> landmarks;
  // Association against the barcodes (unknown association only).
  long associated_readings = 0;
  long wrong_associations = 0;
  long readings = 0, updates = 0, rejected = 0, initialized = 0, removed = 0;
  MrclamStreamCounts stream_counts;
  double filter_seconds = 0.0;
  std::size_t events = 0;
};

/// Runs SLAM for `robot` (1..5). The filter starts at the Vicon pose of the first
/// event, so estimate and ground truth share a frame.
MrclamSlamResult run_mrclam_slam(const MrclamDataset& dataset, int robot, const MrclamSlamOptions& options);

/// Dead reckoning on the same odometry from the same start, for scale.
std::vector<Eigen::Vector3d> mrclam_dead_reckoning(const MrclamDataset& dataset, int robot,
                                                   const std::vector<double>& times);

}  // namespace ekfslam::pipelines
