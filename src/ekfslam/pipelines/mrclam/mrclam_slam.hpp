#pragma once
// EKF-SLAM on UTIAS MRCLAM (Leung et al. 2011): one robot's odometry (v, omega) at
// ~67 Hz and its camera's range-bearing sightings of 15 barcoded landmarks, with
// Vicon ground truth. Odometry and sightings arrive asynchronously: the filter
// integrates the last odometry command up to each event's time.
//
// The noise model (mrclam_calibration.hpp) corrects the odometry (latency, scale)
// and the camera (range bias that depends on range and bearing, bearing bias) before
// the filter sees them, and gives motion-dependent process noise and range-dependent
// measurement noise. With known association the updates are done here, on the
// RangeBearingSlam's filter (sequential or batched, optionally iterated and robust);
// unknown association goes through RangeBearingSlam::observe_unknown.
//
// run_mrclam_localization is the yardstick: the same filter localising against the
// surveyed (true) landmark map instead of building one.
//
// docs/mrclam_slam.md has the measurements behind each part of the model, what did
// not help, and the per-robot figures.

#include <Eigen/Core>
#include <functional>
#include <limits>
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
  /// Known association: readings whose NIS exceeds the chi-square quantile of this
  /// probability (2 dof) are down-weighted Huber-style (noise scaled by NIS / quantile)
  /// instead of being fused at full weight: the camera's error has heavier tails than
  /// a Gaussian. 1 (or more) switches it off.
  double robust_probability = 0.95;
  /// Known association: iterations of the iterated EKF per reading (1 = plain EKF).
  int iterations = 2;
  /// Correlated camera errors: a reading of a landmark read N times in the last
  /// `correlation_window` seconds (itself included) has its variance scaled by
  /// (1 - rho) + rho N (rho from the noise model, per component), so that N strongly
  /// correlated readings count for about one, while a reading after a long gap (a
  /// loop closure) keeps its full weight. 0 switches it off.
  double correlation_window = 5.0;
  /// Known association: estimate the camera's own range scale error and bearing bias
  /// online (two random constants in the state, priors from the calibration robots'
  /// spread): the per-camera part of the error the leave-one-out fit cannot know.
  bool estimate_camera_calibration = false;
  /// Known association: first-estimates Jacobians (FEJ-EKF, Huang et al. 2010) for
  /// the propagation and the updates; overrides `iterations`.
  bool first_estimates_jacobians = false;
  /// FEJ: a landmark whose estimate has moved more than this (m) from its first
  /// estimate is re-linearised there (the first estimate is reset).
  double first_estimate_reset_distance = 0.25;
  /// Known association, delayed initialisation: a landmark first seen while the heading
  /// std relative to the map (the pose's conditioned on the mapped landmarks) exceeds
  /// this (rad; 0 = off), i.e. after a long blind stretch, is not placed
  /// from that badly known pose. Its latest reading is held with the odometry-only
  /// pose since then (and that relative pose's covariance), and the landmark enters
  /// the filter once the heading std is back below the threshold (after a re-sighting
  /// of a mapped landmark), placed through the corrected current pose: the relative
  /// odometry over the hold is good, the absolute heading at the sighting was not.
  /// 0.05 rad: at 4 m such a heading error misplaces a landmark by 0.2 m, the spacing
  /// of Dataset6's landmark clusters.
  double delayed_initialization_heading_sigma = 0.05;
  /// Instead of holding them, place such landmarks at once but provisionally: if the
  /// heading corrections after the next re-sighting of a mapped landmark sum to more
  /// than `provisional_replacement_correction`, they are removed and placed again from their latest readings
  /// (carried by the odometry since) through the corrected pose. On by default; off
  /// (with the threshold above) holds such landmarks instead.
  bool replace_provisional_landmarks = true;
  /// Re-placement: the summed heading correction (rad) beyond which the provisional
  /// landmarks are placed again. Smaller rotations the EKF's update handles: a rotation
  /// by d linearised moves a landmark at range r off by about r d^2 / 2, which at
  /// 0.2 rad and 3.5 m (0.07 m) reaches one reading's range sigma there.
  double provisional_replacement_correction = 0.2;
  /// Delayed initialisation: a landmark held this long (s) enters the filter anyway.
  double delayed_initialization_max_seconds = 30.0;
  /// Known association: fuse a scan's gated readings in one batched update.
  bool batch_update = false;
  CovarianceUpdateForm covariance_form = CovarianceUpdateForm::kJoseph;
  /// Readings beyond this bearing (rad) from the camera axis are dropped (the field of
  /// view's edge, where the range model is least certain). Infinite keeps them all.
  double max_abs_bearing = 1e9;
  /// Unknown association: conservative fusion (RangeBearingSlamConfig::
  /// ambiguity_likelihood_ratio): a pairing is fused only if no other candidate
  /// landmark is at least 1/ratio as likely. 0 fuses every pairing.
  double ambiguity_likelihood_ratio = 0.0;
  /// Unknown association: readings beyond this range (m) do not found landmarks.
  double max_initialization_range = std::numeric_limits<double>::infinity();
  /// Unknown association: fusion gate (RangeBearingSlamConfig::fusion_gate_probability;
  /// 1 = off) and whether the readings it holds back go to the tentative stage.
  double fusion_gate_probability = 1.0;
  bool withheld_to_tentative = true;
  int fusion_gate_recent_scans = 0;
  /// Unknown association: landmarks with this many detections are exempt from the
  /// seldom-seen removal (0 = none).
  int seldom_seen_exempt_detections = 0;
  /// Unknown association, diagnostic only: start the map from the surveyed landmarks
  /// (their Vicon survey sigma as covariance, ids offset so none equals a barcode
  /// subject), to separate the association from the map building it depends on.
  bool seed_surveyed_map = false;
  /// Unknown association by multiple hypotheses (> 1: the beam width; 1 = the single
  /// filter of observe_unknown): each hypothesis a whole filter fed through the known
  /// path's updater; every scan each proposes `hypothesis_branching` assignments.
  int hypotheses = 50;
  int hypothesis_branching = 3;
  /// -2 log of a new landmark's prior odds against a mapped one, added to ln det R.
  /// 50 with the joint likelihood (docs/mrclam_slam.md, stop 14: 30, 40 and 50 measured).
  double new_landmark_cost = 50.0;
  /// Hypothesis merging: a child whose state (pose, map) differs from a cheaper kept one
  /// by at most this in every element [m, rad] is dropped; 0: never. 0.01 keeps the beam
  /// on distinct maps (without it the joint likelihood lost robot 3's map).
  double hypothesis_merge_distance = 0.01;
  /// The hypotheses' likelihood scores a pairing with the noise the update fuses it
  /// with (correlated errors: one reading's R scaled for the landmark's recent readings).
  bool hypothesis_correlated_likelihood = false;
  /// Abstention (0 = off): a reading paired with a mapped landmark is held back (not
  /// fused, not counted as an association) when a proposal of the same parent that
  /// pairs it with another mapped landmark is within a likelihood ratio of this.
  double hypothesis_abstain_ratio = 0.0;
  /// A scan's pairings inside the gate are scored jointly (one stacked innovation with
  /// its full covariance: the pose error they share counts once), not as a sum of
  /// one-reading terms; the k-best proposals are re-ranked by it. Shipped since stop 14.
  bool hypothesis_joint_likelihood = true;
  /// Candidates of a reading: landmarks within this chi-square probability; a
  /// pairing's distance counts at most the `gate_probability` quantile (a robust
  /// likelihood: beyond it the updater rejects the reading, no new landmark needed).
  double hypothesis_search_probability = 0.999999;
  /// Association refinement (mrclam_refinement.hpp; 0 = off; the beam only, hypotheses
  /// > 1): after the beam, up to this many rounds of expectation-maximisation over the
  /// whole log (smooth every pose and landmark to the labels, pair every reading again
  /// from its smoothed pose) and chain flipping, then the known path runs once more with
  /// the refined labels, and that run is the result (the beam's figures: online_*).
  /// A reading is paired only when the runner-up landmark is `refinement_abstain_ratio`
  /// times less likely; the others are held (`withheld`, not associations). On since
  /// stop 15 (docs/mrclam_slam.md).
  int refinement_rounds = 5;
  double refinement_abstain_ratio = 10.0;
  /// Refinement: landmarks closer than this (m) are taken for one.
  double refinement_merge_distance = 0.05;
  /// Refinement: sweeps of chain flipping (MrclamRefinementOptions::flip_sweeps; 0 = off).
  int refinement_flip_sweeps = 1;
  /// Refinement: sweeps of chain flipping over whole visits of a cluster (0 = off).
  int refinement_visit_flip_sweeps = 0;
  /// Diagnostic only: start the refinement from the barcode labels and the surveyed
  /// landmarks instead of the beam's (where does EM go from the truth?).
  bool refinement_from_barcodes = false;
  /// Refinement: correlated camera errors as offsets shared by a landmark's readings
  /// close in time (MrclamRefinementOptions::shared_offsets).
  bool refinement_shared_offsets = false;
  /// Refinement: factors on the odometry's and the readings' noise covariances
  /// (MrclamRefinementOptions::*_variance_scale).
  double refinement_odometry_variance_scale = 1.0;
  double refinement_reading_variance_scale = 1.0;
  /// Refinement: hold readings an alternative labelling within this likelihood ratio
  /// labels otherwise (MrclamRefinementOptions::ambiguity_ratio; 0 = off).
  double refinement_ambiguity_ratio = 30.0;
  /// Refinement: the ambiguity sweep over runs of up to this many segments of a track
  /// split where the landmark's neighbours in view change (0: whole tracks, stop 16).
  int refinement_ambiguity_span_segments = 3;
  /// Refinement: Huber threshold on the odometry factors (MrclamRefinementOptions).
  double refinement_odometry_huber = 0.0;
  /// Diagnostic: also run the hypothesis that follows the barcodes, scored alike
  /// (MrclamSlamResult::barcode_hypothesis_cost).
  bool score_barcode_hypothesis = false;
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

/// One landmark reading and what the association did with it (unknown association).
struct MrclamAssociationRecord {
  double time = 0.0;
  int subject = 0;          ///< the reading's barcode subject (ground truth, not used by the filter)
  LandmarkId landmark = 0;  ///< the filter landmark it went to
  /// Not an association: it founded `landmark` (or, single filter, joined it while
  /// the landmark was still tentative).
  bool started_landmark = false;
  /// Paired but held back as ambiguous (multiple hypotheses with abstention): not fused,
  /// not an association.
  bool withheld = false;
  int landmark_label = -1;        ///< the landmark's label: the majority barcode of its readings
  bool wrong = false;             ///< an association (not started) whose barcode differs from the label
};

struct MrclamSlamResult {
  int robot = 0;
  std::vector<double> times;
  std::vector<Eigen::Vector3d> poses;
  std::vector<Eigen::Matrix3d> covariances;
  // Ground truth at the recorded times, where the Vicon has it, and the estimate then.
  std::vector<double> truth_times;
  std::vector<Eigen::Vector3d> truth_poses;
  std::vector<Eigen::Vector3d> estimates_at_truth;
  std::vector<double> nees;               ///< pose NEES at those times (3 dof)
  std::vector<MrclamLandmarkEstimate> landmarks;  ///< empty for localisation
  // Association against the barcodes (unknown association only). Each filter landmark
  // is labelled with the majority barcode of all readings it received (tentative and
  // fused); a reading fused into a mapped landmark is a wrong association when its
  // barcode differs from that label. wrong_associations / associated_readings is the
  // wrong-association fraction.
  long associated_readings = 0;
  /// Readings the association paired but the conservative fusion held back.
  long withheld_readings = 0;
  /// Diagnostics of the fused readings, labelled by the landmarks' *running* majority
  /// barcode at the time of the reading: wrong ones whose barcode is another mapped
  /// landmark's label (a wrong pairing between mapped landmarks) or no landmark's yet
  /// (an unmapped neighbour's reading absorbed), and the median NIS (2 dof, the
  /// association's one-reading noise) of the right and of the wrong ones.
  long running_wrong_barcode_mapped = 0;
  long running_wrong_barcode_unmapped = 0;
  double median_nis_running_right = 0.0;
  double median_nis_running_wrong = 0.0;
  long wrong_associations = 0;
  /// Every landmark reading in time order, as the result's association (the best
  /// hypothesis's, for multiple hypotheses) labelled it; empty for known association.
  std::vector<MrclamAssociationRecord> association_log;
  /// Landmarks in the final map whose label another landmark of the map already has.
  long duplicate_landmarks = 0;
  /// Multiple-hypothesis association: -2 log likelihood of the beam's best hypothesis
  /// and (MrclamSlamOptions::score_barcode_hypothesis) of the one following the
  /// barcodes; NaN when not run.
  double best_hypothesis_cost = std::numeric_limits<double>::quiet_NaN();
  double barcode_hypothesis_cost = std::numeric_limits<double>::quiet_NaN();
  // Known association: how separable the landmarks are on this run's own map and pose,
  // over the readings of mapped landmarks: readings for which another landmark passes
  // the gate, and for which another landmark is nearer (Mahalanobis) than the true one
  // (what nearest neighbour would get wrong even with this map and pose).
  long separability_readings = 0;
  long separability_other_compatible = 0;
  long separability_other_nearer = 0;
  /// Of those, the readings whose runner-up is 4.6 farther (Mahalanobis squared, a
  /// likelihood ratio of 10) than the nearest landmark inside the gate, and how many of
  /// them the nearest is not the true landmark: what a test abstaining on ambiguous
  /// readings would pair, and get wrong, on this map and pose.
  long separability_unambiguous = 0;
  long separability_unambiguous_wrong = 0;
  /// Association refinement (MrclamSlamOptions::refinement_rounds): the online beam's
  /// own figures (the result above is the refined run's), its estimates at the truth
  /// times, and what the rounds did.
  long online_associated_readings = 0;
  long online_wrong_associations = 0;
  long online_withheld_readings = 0;
  long online_duplicate_landmarks = 0;
  std::vector<Eigen::Vector3d> online_estimates_at_truth;
  int refinement_rounds = 0;
  std::vector<long> refinement_changed;  ///< labels changed per round
  std::vector<double> refinement_cost;   ///< the smoother's cost per round
  /// Its odometry and reading terms per round, the readings paired in each, the scans.
  std::vector<double> refinement_odometry_cost, refinement_reading_cost;
  std::vector<long> refinement_paired;
  long refinement_scans = 0;
  long refinement_ambiguous_held = 0, refinement_ambiguity_alternatives_tried = 0;
  long refinement_merged = 0, refinement_dropped = 0;
  long refinement_flips_tried = 0, refinement_flips_kept = 0;
  long refinement_visit_flips_tried = 0, refinement_visit_flips_kept = 0;
  long readings = 0, updates = 0, rejected = 0, downweighted = 0, initialized = 0, removed = 0;
  long first_estimate_resets = 0;  ///< FEJ re-anchorings
  long delayed_initializations = 0;  ///< landmarks placed after a hold (delayed initialisation)
  /// The camera calibration estimated online (range scale error, bearing bias [rad]).
  Eigen::Vector2d camera_calibration = Eigen::Vector2d::Zero();
  MrclamStreamCounts stream_counts;
  double filter_seconds = 0.0;
  std::size_t events = 0;
};

/// Runs SLAM for `robot` (1..5). The filter starts at the Vicon pose of the first
/// event, so estimate and ground truth share a frame.
MrclamSlamResult run_mrclam_slam(const MrclamDataset& dataset, int robot, const MrclamSlamOptions& options);

/// The same filter (same noise model, events and updates) localising against the
/// surveyed landmark map, which is not estimated (its Vicon std devs are added to
/// the reading noise). The association is always known.
MrclamSlamResult run_mrclam_localization(const MrclamDataset& dataset, int robot,
                                         const MrclamSlamOptions& options);

/// Dead reckoning on the same odometry from the same start, for scale. With a noise
/// model its latency and scale corrections are applied; without, the raw log.
std::vector<Eigen::Vector3d> mrclam_dead_reckoning(const MrclamDataset& dataset, int robot,
                                                   const std::vector<double>& times,
                                                   const MrclamNoiseModel* corrections = nullptr);

/// The figures of a run against the Vicon and the survey.
struct MrclamRunMetrics {
  double ate_rmse = 0.0;          ///< m, no alignment (the filter starts at the Vicon pose)
  double ate_aligned_rmse = 0.0;  ///< m, after the SE(2) alignment of the positions (evo's)
  double landmark_rmse = 0.0;     ///< m, no alignment (0 when no landmarks)
  double landmark_aligned_rmse = 0.0;  ///< m, moved by the trajectory's SE(2) alignment
  std::size_t landmarks = 0;      ///< mapped landmarks with truth
  double nees_mean = 0.0;
  double nees_fraction_in_band = 0.0;  ///< in the single-run 95 % band of chi-square(3)
  std::size_t poses = 0;
};
MrclamRunMetrics mrclam_metrics(const MrclamSlamResult& result);

/// ATE RMSE of other poses at result.truth_times (e.g. dead reckoning), raw or
/// after their own SE(2) alignment.
double mrclam_ate_rmse(const MrclamSlamResult& result, const std::vector<Eigen::Vector3d>& poses_at_truth,
                       bool se2_aligned = false);

}  // namespace ekfslam::pipelines
