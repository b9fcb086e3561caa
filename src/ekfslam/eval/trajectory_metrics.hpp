#pragma once
// Trajectory accuracy, evo-compatible (github.com/MichaelGrupp/evo):
//   - associate_trajectories  = evo.core.sync.associate_trajectories
//   - absolute_trajectory_error = evo_ape, translation part, with -a / -s / --n_to_align
//   - relative_pose_error     = evo_rpe, translation part and rotation angle (deg),
//                               --delta / --delta_unit / --all_pairs
//   - ErrorStatistics         = evo's stats.json (std is the population std, np.std)
// plus an SE(2) alignment for planar robots and a landmark map error.
// tests/test_trajectory_metrics.cpp checks these against evo's own result files.

#include <Eigen/Core>
#include <cstddef>
#include <string_view>
#include <utility>
#include <vector>

#include "ekfslam/eval/alignment.hpp"
#include "ekfslam/io/trajectory_io.hpp"

namespace ekfslam {

/// Summary of a set of non-negative errors, as evo reports them.
struct ErrorStatistics {
  std::size_t count = 0;
  double rmse = 0.0;    ///< sqrt(sse / count)
  double mean = 0.0;
  double median = 0.0;  ///< mean of the two middle values for an even count (np.median)
  double std = 0.0;     ///< population standard deviation, sqrt(mean((e - mean)^2)) (np.std)
  double min = 0.0;
  double max = 0.0;
  double sse = 0.0;     ///< sum of squared errors
};

/// Throws std::invalid_argument for no errors.
ErrorStatistics compute_error_statistics(const std::vector<double>& errors);

struct AssociationOptions {
  double max_time_difference = 0.01;  ///< seconds (evo's --t_max_diff default)
  double estimate_time_offset = 0.0;  ///< added to the estimate's times (evo's --t_offset)
};

/// Two trajectories cut to their matched poses: reference[i] pairs with estimate[i].
/// Times are kept as they were (the offset is used for matching only).
struct AssociatedTrajectories {
  Trajectory reference;
  Trajectory estimate;
};

/// evo's association: each pose of the shorter trajectory is matched to the pose of
/// the longer one nearest in time (first one on ties) if within max_time_difference;
/// a pose of the longer one can be matched more than once. Throws std::runtime_error
/// if nothing matches.
AssociatedTrajectories associate_trajectories(const Trajectory& reference,
                                              const Trajectory& estimate,
                                              const AssociationOptions& options = {});

struct AteOptions {
  /// SE(3) by default, as the TUM benchmark's ATE (evo_ape itself defaults to none).
  AlignmentMode alignment = AlignmentMode::kSE3;
  std::size_t align_first_n = 0;  ///< align on the first N poses only; 0 = all (evo's --n_to_align)
};

struct AteResult {
  ErrorStatistics statistics;
  std::vector<double> errors;  ///< per pose, ||p_ref - (s R p_est + t)||, metres
  Alignment alignment;         ///< applied to the estimate
};

/// Absolute trajectory error on the translation part. The trajectories must be
/// associated (same length, pose i with pose i); throws std::invalid_argument otherwise.
AteResult absolute_trajectory_error(const Trajectory& reference, const Trajectory& estimate,
                                    const AteOptions& options = {});

enum class DeltaUnit {
  kFrames,   ///< index distance
  kMeters,   ///< path length travelled
  kDegrees,  ///< rotation angle
  kRadians,
};

/// "frames" (or "f"), "m" (or "meters"), "deg" (or "degrees"), "rad" (or "radians").
DeltaUnit parse_delta_unit(std::string_view name);

struct RpeOptions {
  double delta = 1.0;                     ///< evo's default: 1 frame
  DeltaUnit delta_unit = DeltaUnit::kFrames;
  bool all_pairs = false;                 ///< every pair delta apart, not only consecutive ones
  double relative_delta_tolerance = 0.1;  ///< all_pairs in m/deg/rad: accept |d - delta| <= tol * delta
  bool pairs_from_reference = false;      ///< pick pairs on the reference (evo picks on the estimate)
  AlignmentMode alignment = AlignmentMode::kNone;  ///< only a scale (kSim3) changes RPE
  std::size_t align_first_n = 0;
};

using PosePairs = std::vector<std::pair<std::size_t, std::size_t>>;

struct RpeResult {
  PosePairs pairs;                         ///< (i, j) index pairs compared
  std::vector<double> translation_errors;  ///< metres
  std::vector<double> rotation_errors_deg;
  ErrorStatistics translation;
  ErrorStatistics rotation_deg;
  Alignment alignment;                     ///< applied to the estimate
};

/// The index pairs evo's RPE compares for `poses` (evo.core.filters).
/// Throws std::invalid_argument for a non-positive delta, a non-integer frame delta,
/// or when no pair qualifies.
PosePairs select_pose_pairs(const Trajectory& poses, const RpeOptions& options);

/// Relative pose error E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) (Q reference, P estimate):
/// ||trans(E_ij)|| and the rotation angle of E_ij in degrees. Trajectories must be
/// associated (same length).
RpeResult relative_pose_error(const Trajectory& reference, const Trajectory& estimate,
                              const RpeOptions& options = {});

struct LandmarkMapError {
  ErrorStatistics statistics;  ///< of the per-landmark position errors
  std::vector<double> errors;  ///< metres, one per landmark (column)
  Alignment alignment;         ///< applied to the estimated map
};

/// Landmark position error: column i of `estimated` is the estimate of column i of
/// `truth`. The map is aligned onto the truth first (kNone, kSE2, kSE3 or kSim3).
LandmarkMapError landmark_map_error(const Eigen::Matrix3Xd& estimated,
                                    const Eigen::Matrix3Xd& truth, AlignmentMode alignment);

/// Planar maps: kNone or kSE2 only (throws std::invalid_argument otherwise).
LandmarkMapError landmark_map_error(const Eigen::Matrix2Xd& estimated,
                                    const Eigen::Matrix2Xd& truth, AlignmentMode alignment);

/// With a given alignment, typically AteResult::alignment, so the map is judged in the
/// frame that the trajectory's alignment picked.
LandmarkMapError landmark_map_error(const Eigen::Matrix3Xd& estimated,
                                    const Eigen::Matrix3Xd& truth, const Alignment& alignment);

/// Planar map with a given alignment: points are lifted to z = 0, moved, and compared
/// in x-y.
LandmarkMapError landmark_map_error(const Eigen::Matrix2Xd& estimated,
                                    const Eigen::Matrix2Xd& truth, const Alignment& alignment);

}  // namespace ekfslam
