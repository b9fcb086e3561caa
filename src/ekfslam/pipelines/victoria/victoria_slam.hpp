#pragma once
// EKF-SLAM on Victoria Park (Guivant & Nebot 2001): a utility car driving through a
// park, dead reckoning (encoder speed at the rear left wheel, steering) at 40 Hz,
// tree trunks detected in each 180-degree laser scan at ~4.7 Hz, intermittent GPS
// for evaluation only. Correspondences are unknown: NN or JCBB per scan.

#include <Eigen/Core>
#include <cstddef>
#include <functional>
#include <numbers>
#include <vector>

#include "ekfslam/io/victoria_park.hpp"
#include "ekfslam/models/ackermann_car.hpp"
#include "ekfslam/pipelines/range_bearing/range_bearing_slam.hpp"

namespace ekfslam::pipelines {

/// Which EKF runs the SLAM: the same equations, the same estimates up to rounding.
enum class VictoriaFilter {
  kCompressed,  ///< CompressedEkfSlam (Guivant & Nebot 2001): updates O(|A|^2), flushes O(n^2 nz)
  kFull,        ///< EkfSlam: every update O(n^2)
};

/// "compressed" / "full".
const char* victoria_filter_name(VictoriaFilter filter);

struct VictoriaSlamOptions {
  models::AckermannCarGeometry geometry;
  AssociationMethod association = AssociationMethod::kJcbb;
  VictoriaFilter filter = VictoriaFilter::kCompressed;
  /// Compressed filter: landmarks that may be active at once before a flush, and how
  /// many of the most recently updated stay active after one.
  std::size_t max_active_landmarks = 40;
  std::size_t keep_recent_landmarks = 20;
  // Control noise of the dead reckoning, per reading held over its 25 ms.
  double sigma_speed = 0.5;      ///< m/s
  double sigma_steering = 0.02;  ///< rad (docs/victoria_park.md: why)
  // Tree detections.
  double sigma_range = 0.5;     ///< m
  double sigma_bearing = 0.02;  ///< rad
  /// Added to every body-frame bearing. The tree file's extractor (dataProcess.m of
  /// ningwak/EL2320_project) puts a tree at ray index alphaStart + alpha/2 for a
  /// segment of alpha rays starting at alphaStart, half a ray (0.25 degrees) past the
  /// segment's centre alphaStart + (alpha - 1)/2; this takes it back.
  double bearing_correction = -0.25 * std::numbers::pi / 180.0;  ///< rad
  /// m: farther detections are discarded. Beyond 20 m a trunk spans one or two 0.5-degree
  /// rays, so the extractor's radius, range (last ray + radius) and bearing are coarse.
  double max_range = 20.0;
  double min_radius = 0.0;  ///< m
  double max_radius = 1.0;  ///< m: larger "trunks" are walls or long segments
  double gate_probability = 0.999;
  int confirmations_to_initialize = 2;
  /// One batched update per scan (fewer, larger rank updates) instead of one per tree.
  bool batch_update = false;
  /// Stop after this many laser scans (0 = the whole data set): a prefix of the run,
  /// GPS fixes included only up to the last scan.
  std::size_t max_scans = 0;
  /// Called every ~5 % of the events with the fraction done.
  std::function<void(double)> progress;
};

struct VictoriaSlamResult {
  std::vector<double> times;  ///< one pose per laser scan
  std::vector<Eigen::Vector3d> poses;
  std::vector<double> gps_times;
  std::vector<Eigen::Vector2d> gps_positions;
  std::vector<Eigen::Vector2d> estimate_at_gps;        ///< filter position at each GPS fix
  std::vector<Eigen::Vector2d> dead_reckoning_at_gps;  ///< the same for dead reckoning
  std::vector<Eigen::Vector3d> dead_reckoning;         ///< at `times`
  std::vector<LandmarkId> landmark_ids;
  std::vector<Eigen::Vector2d> landmark_means;
  std::vector<Eigen::Matrix2d> landmark_covariances;
  long scans = 0, detections = 0, detections_used = 0;
  long updates = 0, initialized = 0, rejected = 0, removed = 0;
  /// Sum of the fused readings' normalised innovation squared (2 dof each): a
  /// consistent filter averages 2 per update.
  double nis_sum = 0.0;
  double filter_seconds = 0.0;      ///< wall time of the filter loop (reading the files excluded)
  double filter_cpu_seconds = 0.0;  ///< CPU time of the same loop (this thread)
  /// Wall time per phase of the loop (they add up to filter_seconds, up to the clock reads).
  double predict_seconds = 0.0;
  double observe_seconds = 0.0;      ///< observe_unknown: association and updates
  double association_seconds = 0.0;  ///< of which candidate selection + association (CPU)
  std::size_t flushes = 0;           ///< compressed filter: global steps
  const char* filter_name = "";
};

/// Runs SLAM over the whole data set. The filter starts at the origin with heading 0;
/// evaluation aligns the estimate to GPS (SE(2)).
VictoriaSlamResult run_victoria_slam(const VictoriaParkData& data,
                                     const VictoriaSlamOptions& options);

}  // namespace ekfslam::pipelines
