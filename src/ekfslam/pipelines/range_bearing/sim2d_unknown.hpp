#pragma once
// Range-bearing EKF-SLAM with unknown correspondences on the 2D simulator, and the
// scoring of its associations against the simulator's true landmark indices.
// Shared by the tests and any command that wants the figures.

#include <Eigen/Core>
#include <vector>

#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"
#include "ekfslam/pipelines/range_bearing/sim2d_slam.hpp"
#include "ekfslam/sim/world2d.hpp"

namespace ekfslam::pipelines {

/// matched_slam_config plus the simulator's sensor footprint (range, field of view),
/// which observe_unknown uses to pick candidates and to predict visibility.
RangeBearingSlamConfig matched_unknown_config(const sim::Sim2dConfig& config);

struct Sim2dUnknownResult {
  std::vector<Eigen::Vector3d> estimated_poses;
  std::vector<Eigen::Vector3d> true_poses;
  std::vector<Eigen::Matrix3d> pose_covariances;
  /// Per step, per reading: ScanStatistics::assigned and ::tentative_ids.
  std::vector<std::vector<LandmarkId>> assigned;
  std::vector<std::vector<LandmarkId>> tentative_ids;
  /// The final map (truth left zero; score_associations matches it).
  std::vector<LandmarkEstimate> landmarks;
  long readings = 0, updates = 0, initialized = 0, rejected = 0, ambiguous = 0, removed = 0,
       outliers = 0;
  long capped_scans = 0;                 ///< scans where JCBB hit its node cap
  std::size_t max_nodes = 0;             ///< most JCBB nodes in one scan
  std::size_t total_nodes = 0;           ///< JCBB nodes over the run
  std::size_t pairs_tested = 0;          ///< (reading, landmark) pairs scored over the run
  double filter_seconds = 0.0;           ///< thread CPU time in predict + observe_unknown
  double max_scan_seconds = 0.0;         ///< slowest scan
  double association_seconds = 0.0;      ///< of filter_seconds, candidates + association
  double max_association_seconds = 0.0;  ///< slowest scan's association
};

/// Runs SLAM with unknown correspondences; the start pose is drawn exactly as
/// run_sim2d_slam draws it, so the two runs on one simulation are comparable.
Sim2dUnknownResult run_sim2d_unknown(const sim::Simulation2d& simulation,
                                     const RangeBearingSlamConfig& config, AssociationMethod method,
                                     const Eigen::Vector3d& initial_sigma = Eigen::Vector3d(0.01,
                                                                                            0.01,
                                                                                            0.002));

/// The associations of a run against the truth. Each filter landmark (mapped,
/// removed or still tentative at the end) is matched to the true landmark most of
/// its readings came from (a garbage reading counts as "clutter"); a reading that
/// updated a mapped landmark is wrong if it is garbage or came from another true
/// landmark.
struct AssociationScore {
  long assigned = 0;            ///< readings that updated a mapped landmark
  long wrong = 0;               ///< of those, wrong (garbage ones included)
  long outliers_assigned = 0;   ///< garbage readings that updated a landmark (in `wrong`)
  long good_readings = 0;       ///< readings that are not garbage
  long good_paired = 0;         ///< of those, paired with their own true landmark
  int map_landmarks = 0;        ///< in the final map
  int clutter_landmarks = 0;    ///< final map landmarks made mostly of garbage readings
  int unmatched_landmarks = 0;  ///< final map landmarks with no true landmark within match_radius
  int duplicate_landmarks = 0;  ///< final map landmarks beyond the first for one true landmark
  int true_landmarks_seen = 0;  ///< true landmarks with at least one good reading
  double ate_rmse = 0.0;        ///< position RMSE over the steps, m (same frame by construction)

  double wrong_rate() const {
    return assigned > 0 ? static_cast<double>(wrong) / static_cast<double>(assigned) : 0.0;
  }
};
AssociationScore score_associations(const sim::Simulation2d& simulation,
                                    const Sim2dUnknownResult& result, double match_radius = 1.0);

}  // namespace ekfslam::pipelines
