#pragma once
// Files and figures of a planar SLAM run, shared by the sim2d, mrclam and victoria
// commands: TUM trajectories, landmark CSV/PLY, map and time-series plots, and the
// ATE/RPE figures that go into summary.json.

#include <Eigen/Core>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "ekfslam/eval/trajectory_metrics.hpp"
#include "ekfslam/io/landmark_map_io.hpp"

namespace ekfslam::app {

struct PlanarRun {
  std::string title;
  std::vector<double> times;
  std::vector<Eigen::Vector3d> poses;
  // Reference (ground truth or GPS) with its own times; may be empty.
  std::vector<double> reference_times;
  std::vector<Eigen::Vector3d> reference_poses;
  std::string reference_label = "ground truth";
  bool reference_has_heading = true;  ///< false for GPS positions
  /// false: the reference is only drawn (the caller evaluates it, e.g. GPS fixes at
  /// their own times); no ATE/RPE, errors.svg or reference.tum from here.
  bool evaluate_reference = true;
  std::vector<Eigen::Vector3d> dead_reckoning;  ///< at `times`; may be empty
  std::vector<LandmarkRecord> landmarks;
  std::vector<Eigen::Vector2d> true_landmarks;
  // Pose NEES at reference_times (may be empty) and its single-run 95 % band.
  std::vector<double> nees;
};

struct PlanarRunFigures {
  AteResult ate;          ///< no alignment (estimate and reference share a frame)
  AteResult ate_aligned;  ///< after SE(2) alignment
  AteResult dead_reckoning_ate;
  bool has_reference = false;
  bool has_dead_reckoning = false;
  double nees_mean = 0.0;
  double nees_fraction_in_band = 0.0;
  nlohmann::json json;  ///< the figures, for summary.json
};

Trajectory planar_to_trajectory(const std::vector<double>& times, const std::vector<Eigen::Vector3d>& poses);
nlohmann::json statistics_json(const ErrorStatistics& s);

/// Computes the figures and writes trajectory.tum (+ reference.tum, dead_reckoning.tum),
/// landmarks.csv, landmarks.ply, map.svg, errors.svg and nees.svg into `out`.
PlanarRunFigures write_planar_run(const std::filesystem::path& out, const PlanarRun& run);

}  // namespace ekfslam::app
