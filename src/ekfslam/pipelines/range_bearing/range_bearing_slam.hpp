#pragma once
// Planar range-bearing EKF-SLAM: a 3-dof pose (x, y, theta) and 2D point landmarks.
// The machinery the MRCLAM, Victoria Park, laser-camera and ceiling systems share.

#include <Eigen/Core>
#include <functional>
#include <unordered_map>
#include <vector>

#include "ekfslam/core/ekf_slam.hpp"
#include "ekfslam/models/range_bearing_2d.hpp"

namespace ekfslam::pipelines {

/// One range-bearing reading; `landmark` is the known correspondence (a barcode, a
/// simulator index).
struct RangeBearingReading {
  LandmarkId landmark = -1;
  Eigen::Vector2d range_bearing = Eigen::Vector2d::Zero();
};

struct RangeBearingSlamConfig {
  // Odometry noise of the unicycle controls (v, omega), per reading.
  double sigma_speed = 0.1;       ///< m/s
  double sigma_turn_rate = 0.035; ///< rad/s
  // Sensor noise; `measurement_noise`, when set, overrides it per reading
  // (e.g. range noise growing with distance).
  double sigma_range = 0.1;       ///< m
  double sigma_bearing = 0.0175;  ///< rad
  std::function<Eigen::Matrix2d(const Eigen::Vector2d& range_bearing)> measurement_noise;
  /// Readings of known landmarks beyond this chi-square gate (2 dof) are rejected as
  /// outliers. 1 - 1e-4 keeps all but one in ten thousand valid readings.
  double gate_probability = 0.9999;
  /// Readings of an unseen landmark that must agree (within the gate) before it enters
  /// the map: 1 initialises on first sight; 2 keeps a lone garbage reading out.
  int confirmations_to_initialize = 2;
  /// A mapped landmark whose readings fail the gate this many times in a row is
  /// taken to be corrupted (initialised from, or pulled by, a bad reading): it is
  /// removed and re-enters through the confirmation stage. 0 never removes.
  int max_consecutive_rejections = 5;
  /// One batched update per scan instead of one update per reading.
  bool batch_update = false;
  CovarianceUpdateForm covariance_form = CovarianceUpdateForm::kStandard;
  models::RangeBearingSensor sensor;  ///< mount offset of the sensor on the body
};

/// What one scan did to the filter.
struct ScanStatistics {
  int updated = 0;      ///< readings fused into known landmarks
  int initialized = 0;  ///< new landmarks
  int rejected = 0;     ///< readings failing the gate
  int tentative = 0;    ///< readings held for a landmark not yet confirmed
  int removed = 0;      ///< landmarks dropped after repeated rejections
  double nis_sum = 0.0; ///< sum of the accepted readings' NIS (2 dof each)
};

class RangeBearingSlam {
 public:
  RangeBearingSlam(const RangeBearingSlamConfig& config, const Eigen::Vector3d& initial_pose,
                   const Eigen::Matrix3d& initial_covariance = Eigen::Matrix3d::Zero());

  /// Unicycle prediction with the measured (v, omega) held over dt.
  void predict_unicycle(const Eigen::Vector2d& odometry, double dt);
  /// Generic prediction (e.g. the Ackermann car): new pose, F and noise in pose coordinates.
  void predict(const Eigen::Vector3d& new_pose, const Eigen::Matrix3d& F, const Eigen::Matrix3d& Q);

  /// Fuses a scan with known correspondences: known landmarks are updated (gated),
  /// unseen ones initialised through the inverse observation model.
  ScanStatistics observe_known(const std::vector<RangeBearingReading>& readings);

  /// The observation of landmark `id`, linearised at the current mean.
  LinearizedObservation linearize(LandmarkId id, const Eigen::Vector2d& range_bearing) const;
  /// Adds landmark `id` from one reading.
  void initialize_landmark(LandmarkId id, const Eigen::Vector2d& range_bearing);

  Eigen::Vector3d pose() const { return filter_.platform_mean(); }
  Eigen::Matrix3d pose_covariance() const { return filter_.platform_covariance(); }
  const EkfSlam& filter() const { return filter_; }
  EkfSlam& filter() { return filter_; }
  const RangeBearingSlamConfig& config() const { return config_; }

 private:
  Eigen::Matrix2d noise_for(const Eigen::Vector2d& range_bearing) const;
  void wrap_heading();
  /// Books a gate rejection of a mapped landmark; true if it was removed for it.
  bool note_rejection(LandmarkId id, const Eigen::Vector2d& range_bearing, double gate);
  /// Handles a reading of a landmark not in the map yet; true if it was initialised.
  bool consider_new_landmark(LandmarkId id, const Eigen::Vector2d& range_bearing, double gate);

  // A landmark seen but not confirmed yet: where its readings put it, and how sure.
  struct Candidate {
    Eigen::Vector2d position;
    Eigen::Matrix2d covariance;
    int agreeing = 1;
  };
  std::unordered_map<LandmarkId, Candidate> candidates_;
  std::unordered_map<LandmarkId, int> consecutive_rejections_;

  RangeBearingSlamConfig config_;
  EkfSlam filter_;
};

}  // namespace ekfslam::pipelines
