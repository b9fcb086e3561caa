#pragma once
// Planar range-bearing EKF-SLAM: a 3-dof pose (x, y, theta) and 2D point landmarks.
// The machinery the MRCLAM, Victoria Park, laser-camera and ceiling systems share.

#include <Eigen/Core>
#include <cstddef>
#include <functional>
#include <limits>
#include <numbers>
#include <unordered_map>
#include <vector>

#include "ekfslam/association/associate.hpp"
#include "ekfslam/core/compressed_ekf_slam.hpp"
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
  double sigma_speed = 0.1;        ///< m/s
  double sigma_turn_rate = 0.035;  ///< rad/s
  // Sensor noise; `measurement_noise`, when set, overrides it per reading
  // (e.g. range noise growing with distance).
  double sigma_range = 0.1;       ///< m
  double sigma_bearing = 0.0175;  ///< rad
  std::function<Eigen::Matrix2d(const Eigen::Vector2d& range_bearing)> measurement_noise;
  /// observe_unknown: when set, the noise with which a reading paired with mapped
  /// landmark `id` is fused, as a function of its default noise above (e.g. a variance
  /// scale for errors correlated across the recent readings of the landmark, which
  /// weights the information, not the spread of one reading). The compatibility tests
  /// keep the default noise.
  std::function<Eigen::Matrix2d(LandmarkId id, const Eigen::Vector2d& range_bearing,
                                const Eigen::Matrix2d& noise)>
      update_noise;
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
  /// observe_unknown: the scan's pairings are linearised once at the prior mean and
  /// fused in one update; sequential (the default) re-linearises each reading at the
  /// mean the previous one left. Measured with JCBB on the simulator: the same to 1 %
  /// in the normal world; with sparse, noisy scans sequential made fewer wrong
  /// associations on each of six seeds (1.1 % against 1.8 %; one batch run lost track
  /// and duplicated 73 landmarks), ATE mixed. So sequential stays the default.
  bool batch_update = false;
  CovarianceUpdateForm covariance_form = CovarianceUpdateForm::kStandard;
  models::RangeBearingSensor sensor;  ///< mount offset of the sensor on the body

  // ---- Unknown correspondences (observe_unknown) ----
  // `gate_probability` is the individual-compatibility gate; `confirmations_to_initialize`
  // the agreeing readings a tentative landmark needs before it enters the map.
  /// The sensor's footprint: which mapped landmarks are candidates for a reading and
  /// which are expected to be seen. With an infinite range and a full circle every
  /// landmark is a candidate and the seldom-seen removal is off (nothing is ever
  /// predicted out of view).
  double max_range = std::numeric_limits<double>::infinity();  ///< m
  double field_of_view = 2.0 * std::numbers::pi;  ///< rad, centred on the sensor heading
  /// Mapped landmarks up to this far (m) outside the footprint are still candidates,
  /// for the pose and map errors.
  double candidate_margin = 3.0;
  /// The sensor reads each landmark at most once per scan (e.g. one sighting per
  /// barcode per camera image): a reading left unpaired because every landmark it is
  /// compatible with went to another reading of the scan cannot be of those, so it goes
  /// to the tentative stage (a new landmark next to a mapped one) instead of being
  /// dropped as ambiguous.
  bool one_reading_per_landmark = false;
  /// Pre-filter: a (reading, landmark) pair is scored only if the reading, placed in
  /// the map from the current pose, lies within this distance (m) of the landmark's
  /// mean. Infinite = off; the footprint pre-selection above is usually enough.
  double association_radius = std::numeric_limits<double>::infinity();
  /// Keep at most this many candidates per reading, the most compatible (0 = all).
  std::size_t max_candidates_per_reading = 0;
  /// JCBB: probability of the joint chi-square test (2k dof) and the node cap.
  association::JcbbOptions jcbb;
  /// A tentative landmark must gather `confirmations_to_initialize` agreeing readings
  /// within this many scans of its first reading, or it is dropped as clutter.
  int tentative_window = 10;
  /// Seldom-seen removal: once a mapped landmark has been predicted inside the
  /// footprint (shrunk by 2 sigma) in `detection_min_visible` scans since it entered
  /// the map, it is removed if readings were associated to it in fewer than
  /// `min_detection_ratio` of them: clutter that slipped through the confirmation
  /// stage, or a duplicate. 0 disables.
  int detection_min_visible = 10;
  double min_detection_ratio = 0.3;
  /// A landmark with at least this many detections is kept by the seldom-seen test
  /// (it is not clutter; a spell of missed readings is occlusion or a neighbour
  /// taking its readings). 0 = no such exemption.
  int seldom_seen_exempt_detections = 0;
  /// Probation: a landmark that got fewer than `probation_min_detections` associated
  /// readings in its first `probation_scans` scans in the map is removed, whether or
  /// not it was predicted visible (clutter placed where the footprint test never
  /// looks again, e.g. at the edge of the field of view). 0 disables.
  int probation_scans = 30;
  int probation_min_detections = 2;
  /// Conservative fusion (sequential updates): a paired reading is fused only if its
  /// pairing is unambiguous, i.e. no other candidate landmark of the reading has a
  /// likelihood (Gaussian density of the innovation, one reading's default noise) of
  /// at least 1 / `ambiguity_likelihood_ratio` of the chosen one's. The scan's readings
  /// go most distinct first and each is re-tested after the earlier ones' updates
  /// (they share the pose error, so one fused cluster member often resolves the next).
  /// A withheld reading still counts as a detection of the chosen landmark for the
  /// seldom-seen and probation tests, so close neighbours are not starved out of the
  /// map. 0 = off (fuse every pairing the association chose).
  double ambiguity_likelihood_ratio = 0.0;
  /// Fusion gate (sequential updates): a paired reading whose squared Mahalanobis
  /// distance (at the mean the scan's earlier updates left) exceeds the chi-square
  /// quantile of this probability is not fused; it counts as a detection of its
  /// landmark and goes to the tentative stage instead, where readings of an unmapped
  /// close neighbour (which pass the association gate of the mapped landmark, offset
  /// by the neighbour spacing) can agree and found their own landmark. 1 = off.
  double fusion_gate_probability = 1.0;
  /// Whether readings held back by the fusion gate go to the tentative stage.
  bool withheld_to_tentative = true;
  /// The fusion gate applies only to a landmark fused within this many scans (its
  /// errors are then correlated with the reading's, so a true reading lies much closer
  /// than the one-reading test says); after a longer gap (drift, a loop closure) the
  /// reading is fused within the association gate. 0 = the fusion gate always applies.
  int fusion_gate_recent_scans = 0;
  /// Readings farther than this (m) neither start nor confirm a tentative landmark:
  /// a landmark placed from a long-range reading (range sigma above half the spacing
  /// of close landmarks) can sit between two of them and absorb both. Infinite = off.
  double max_initialization_range = std::numeric_limits<double>::infinity();
};

using association::AssociationMethod;

/// What one scan did to the filter.
struct ScanStatistics {
  int updated = 0;       ///< readings fused into known landmarks
  int initialized = 0;   ///< new landmarks
  int rejected = 0;      ///< readings failing the gate
  int tentative = 0;     ///< readings held for a landmark not yet confirmed
  int removed = 0;       ///< landmarks dropped after repeated rejections
  double nis_sum = 0.0;  ///< sum of the accepted readings' NIS (2 dof each)

  // Filled by observe_unknown only; the vectors have one entry per reading.
  /// The mapped landmark the reading updated; -1 if none (new, tentative or rejected).
  std::vector<LandmarkId> assigned;
  /// Squared Mahalanobis distance of each fused reading (0 if not fused).
  std::vector<double> fused_nis;
  /// The tentative landmark the reading started or agreed with, which keeps its id
  /// once it enters the map (also set for the reading that makes it enter); -1 if none.
  std::vector<LandmarkId> tentative_ids;
  std::vector<LandmarkId> initialized_ids;  ///< landmarks that entered the map this scan
  std::vector<LandmarkId> removed_ids;      ///< landmarks removed this scan
  /// Readings individually compatible with a mapped landmark but left unpaired by the
  /// association (counted in `rejected` too): kept out of the new-landmark stage so
  /// they cannot duplicate a mapped landmark.
  int ambiguous = 0;
  /// Readings paired by the association but not fused because the pairing was
  /// ambiguous (ambiguity_likelihood_ratio); not counted in `rejected`.
  int withheld = 0;
  std::size_t pairs_tested = 0;       ///< (reading, landmark) pairs scored
  std::size_t association_nodes = 0;  ///< JCBB nodes visited
  bool association_complete = true;   ///< false if JCBB hit its node cap
  double association_seconds = 0.0;   ///< thread CPU time of candidate selection + association
};

/// A landmark seen but not yet confirmed by observe_unknown.
struct TentativeLandmark {
  LandmarkId id = -1;                                    ///< the id it will have in the map
  Eigen::Vector2d position = Eigen::Vector2d::Zero();    ///< placement of its latest reading
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();  ///< of that placement
  int agreeing = 1;                                      ///< readings so far, the first included
  long first_scan = 0;  ///< observe_unknown scan counter at its first reading
  long last_scan = 0;
};

/// `Filter` is EkfSlam (RangeBearingSlam) or CompressedEkfSlam
/// (CompressedRangeBearingSlam): the same equations, so the same estimates up to
/// rounding; the compressed filter's updates cost O(|A|^2) in the active set
/// instead of O(n^2) in the map (Guivant & Nebot 2001).
template <class Filter>
class BasicRangeBearingSlam {
 public:
  BasicRangeBearingSlam(const RangeBearingSlamConfig& config, const Eigen::Vector3d& initial_pose,
                        const Eigen::Matrix3d& initial_covariance = Eigen::Matrix3d::Zero());

  /// Unicycle prediction with the measured (v, omega) held over dt.
  void predict_unicycle(const Eigen::Vector2d& odometry, double dt);
  /// Generic prediction (e.g. the Ackermann car): new pose, F and noise in pose coordinates.
  void predict(const Eigen::Vector3d& new_pose, const Eigen::Matrix3d& F, const Eigen::Matrix3d& Q);

  /// Fuses a scan with known correspondences: known landmarks are updated (gated),
  /// unseen ones initialised through the inverse observation model.
  ScanStatistics observe_known(const std::vector<RangeBearingReading>& readings);

  /// Fuses a scan with unknown correspondences (readings are (range, bearing)):
  ///  1. candidates: mapped landmarks within the footprint plus `candidate_margin`,
  ///     optionally pre-filtered by `association_radius`;
  ///  2. individual compatibility (gate_probability, 2 dof) and `method` choose the
  ///     pairings; paired readings update their landmarks (sequentially or batched);
  ///  3. readings with no compatible mapped landmark go to the tentative stage: a
  ///     tentative landmark enters the map after `confirmations_to_initialize`
  ///     agreeing readings within `tentative_window` scans; readings compatible with
  ///     a mapped landmark but left unpaired are rejected (`ambiguous`);
  ///  4. landmarks seldom associated while predicted visible, or not re-observed
  ///     during their probation, are removed.
  /// Cost: O(map) cheap distance tests, then O(readings x nearby landmarks) small
  /// products, then the association (JCBB: see jcbb.hpp), then the updates.
  /// Landmark ids are allocated here (0, 1, ...); do not mix with observe_known ids.
  ScanStatistics observe_unknown(const std::vector<Eigen::Vector2d>& readings,
                                 AssociationMethod method = AssociationMethod::kJcbb);

  /// The tentative landmarks of observe_unknown, not yet in the map.
  const std::vector<TentativeLandmark>& tentative_landmarks() const { return tentatives_; }
  /// observe_unknown calls so far.
  long scan_count() const { return scan_; }

  /// The observation of landmark `id`, linearised at the current mean.
  LinearizedObservation linearize(LandmarkId id, const Eigen::Vector2d& range_bearing) const;
  /// Adds landmark `id` from one reading.
  void initialize_landmark(LandmarkId id, const Eigen::Vector2d& range_bearing);

  Eigen::Vector3d pose() const { return filter_.platform_mean(); }
  Eigen::Matrix3d pose_covariance() const { return filter_.platform_covariance(); }
  const Filter& filter() const { return filter_; }
  Filter& filter() { return filter_; }
  const RangeBearingSlamConfig& config() const { return config_; }

 private:
  Eigen::Matrix2d noise_for(const Eigen::Vector2d& range_bearing) const;
  /// The observation of landmark `id` at `landmark_mean`, its state block at column
  /// `column` (of the filter, or of the association's marginal filter).
  LinearizedObservation linearize_at(LandmarkId id, const Eigen::Vector2d& landmark_mean,
                                     Eigen::Index column,
                                     const Eigen::Vector2d& range_bearing) const;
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

  // observe_unknown state.
  struct Visibility {
    int visible = 0;   ///< scans predicted in view since the landmark entered the map
    int detected = 0;  ///< of those, scans with a reading associated to it
  };
  /// Placement of a reading in the map from the current pose, with its covariance.
  void place_reading(const Eigen::Vector2d& range_bearing, Eigen::Vector2d& position,
                     Eigen::Matrix2d& covariance) const;
  LandmarkId allocate_id();
  void handle_new_readings(const std::vector<Eigen::Vector2d>& readings,
                           const std::vector<std::size_t>& fresh, double gate,
                           ScanStatistics& stats);
  std::vector<TentativeLandmark> tentatives_;
  std::unordered_map<LandmarkId, Visibility> visibility_;
  struct Probation {
    LandmarkId id;
    long mapped_scan;
    int detections;
  };
  std::vector<Probation> probation_;
  std::unordered_map<LandmarkId, long> last_fused_scan_;
  LandmarkId next_id_ = 0;
  long scan_ = 0;

  RangeBearingSlamConfig config_;
  Filter filter_;
};

using RangeBearingSlam = BasicRangeBearingSlam<EkfSlam>;
using CompressedRangeBearingSlam = BasicRangeBearingSlam<CompressedEkfSlam>;
extern template class BasicRangeBearingSlam<EkfSlam>;
extern template class BasicRangeBearingSlam<CompressedEkfSlam>;

}  // namespace ekfslam::pipelines
