#pragma once
// Association refinement for MRCLAM's unknown association: expectation-maximisation over
// the whole log (after Dellaert et al., "EM, MCMC and chain flipping for structure from
// motion with unknown correspondence", 2003, here with hard assignments).
//
// The online beam pairs each reading against the map and pose *as they were then*;
// early in a cluster's life its members are not yet separable and the beam's labels
// carry that. Here the labels are revisited with everything the log holds:
//  - M step: a batch smoother (landmark_graph_smoother.hpp) fits every scan's pose and
//    every landmark to the current labels and the odometry;
//  - E step: every reading is paired again, against the smoothed landmarks from its
//    smoothed pose, by its Mahalanobis distance under the reading's noise. It is paired
//    only when its nearest landmark is inside the gate and the runner-up is a likelihood
//    ratio `abstain_ratio` less likely; otherwise it is held (no label). Two readings
//    of one image on one landmark are both held (one image never sees a landmark twice).
// Landmarks closer than `merge_distance` are merged, and one left with fewer than
// `min_readings` readings is dropped. The rounds stop when no label changes.
//
// Hard EM stops in a local optimum: a run of images in which one landmark's readings
// went to its neighbour moves the smoothed poses of those images with them, and every
// reading then confirms its label. Chain flipping (Dellaert et al.) leaves it: for each
// track (a landmark's readings in successive images) and each neighbouring landmark, the
// two labels are swapped in the track's images and the poses of a window around it
// re-fitted, the map held; a swap that lowers the window's cost is kept, then EM runs
// again. Measured on MRCLAM (docs/mrclam_slam.md): the barcode labels are cheaper than
// where EM alone stops, and EM started from them stays there.
//
// Nothing here reads a barcode: the input is the readings, the odometry and the beam's
// labels; the barcodes only score the result afterwards (mrclam_slam.cpp).

#include <Eigen/Core>
#include <functional>
#include <vector>

#include "ekfslam/core/ekf_slam.hpp"

namespace ekfslam::pipelines {

/// One camera image as the online run saw it.
struct MrclamScanRecord {
  double time = 0.0;
  std::vector<Eigen::Vector2d> z;  ///< corrected (range, bearing) of its landmark readings
  /// The online filter's pose after the image (the smoother's starting value).
  Eigen::Vector3d pose = Eigen::Vector3d::Zero();
  /// Odometry since the previous record (the first: since the start), in the previous
  /// pose's frame, and its covariance under the filter's process noise.
  Eigen::Vector3d odometry_delta = Eigen::Vector3d::Zero();
  Eigen::Matrix3d odometry_covariance = Eigen::Matrix3d::Zero();
};

/// labels[scan][reading]: the landmark a reading is paired with, or kHeldReading.
using MrclamReadingLabels = std::vector<std::vector<LandmarkId>>;
inline constexpr LandmarkId kHeldReading = -1;

struct MrclamRefinementInput {
  Eigen::Vector3d start_pose = Eigen::Vector3d::Zero();
  Eigen::Matrix3d start_covariance = Eigen::Matrix3d::Identity() * 1e-6;
  std::vector<MrclamScanRecord> scans;
  std::vector<std::pair<LandmarkId, Eigen::Vector2d>> landmarks;  ///< the online map
  MrclamReadingLabels labels;                                       ///< the online labels
  /// Noise covariance of a reading (corrected range, bearing).
  std::function<Eigen::Matrix2d(const Eigen::Vector2d&)> reading_noise;
  /// Correlation of successive readings' errors (range, bearing) of one landmark
  /// (MrclamNoiseModel::*_error_correlation); 0: white.
  Eigen::Vector2d error_correlation = Eigen::Vector2d::Zero();
};

struct MrclamRefinementOptions {
  int rounds = 5;
  double abstain_ratio = 10.0;      ///< > 1
  double gate_probability = 0.999;  ///< chi-square, 2 dof
  double merge_distance = 0.05;     ///< m; Dataset6's closest landmarks are 0.15 m apart
  int min_readings = 3;
  /// Chain flipping: sweeps (0 = off), neighbours within this distance (m), tracks split
  /// where images are more than `track_gap` (s) apart or longer than `track_images`,
  /// windows `window_margin` images wider than the track on each side.
  int flip_sweeps = 5;
  double neighbour_distance = 0.6;
  double track_gap = 1.0;
  int track_images = 25;
  int window_margin = 40;
  /// Chain flipping over whole visits of a cluster, judged by the whole log
  /// re-smoothed: sweeps (0 = off), and the gap (s) that ends a visit.
  int visit_flip_sweeps = 2;
  double visit_gap = 5.0;
  /// Correlated errors (with input.error_correlation > 0): a landmark's readings less
  /// than `offset_gap` s apart, over at most `offset_duration` s, share an error offset
  /// (LandmarkGraph::offsets) carrying the correlated part of their noise.
  bool shared_offsets = false;
  /// Factors on the odometry's and the readings' noise covariances in the smoother and
  /// the pairing (1: the filter's noise model).
  double odometry_variance_scale = 1.0;
  double reading_variance_scale = 1.0;
  /// After the last round, hold the readings the data do not decide: for every track, the
  /// relabellings chain flipping tries (re-paired and re-fitted as there); a reading that
  /// one within this likelihood ratio of the current labelling labels otherwise is held
  /// (0: off). Dellaert et al. sample such alternatives (MCMC) for the posterior of each
  /// label; the window costs compare the main ones directly.
  double ambiguity_ratio = 0.0;
  /// The ambiguity sweep's tracks (0: whole tracks, as chain flipping's): split where the
  /// set of the landmark's neighbours seen in the same image changes, and every run of up
  /// to this many consecutive segments tried. A chain shifted one landmark along a cluster
  /// starts and ends where a neighbour comes into view or leaves it, often inside a track.
  int ambiguity_span_segments = 0;
  /// Huber threshold on the odometry factors' whitened residuals (sigmas; <= 0: off).
  double odometry_huber_threshold = 0.0;
  double offset_gap = 2.0;
  double offset_duration = 10.0;
};

struct MrclamRefinementResult {
  MrclamReadingLabels labels;
  std::vector<std::pair<LandmarkId, Eigen::Vector2d>> landmarks;  ///< smoothed, after the last round
  std::vector<Eigen::Vector3d> poses;                             ///< smoothed, one per scan
  int rounds = 0;
  std::vector<long> changed_per_round;  ///< labels that changed in each E step
  std::vector<double> cost_per_round;   ///< the smoother's (robust) cost in each M step
  /// Its odometry and reading terms, and the readings paired in it (the reading term
  /// has 2 per reading, the odometry term 3 per scan: the degrees of freedom to hold
  /// them against, less the 3 per scan and 2 per landmark the fit takes).
  std::vector<double> odometry_cost_per_round, reading_cost_per_round;
  std::vector<long> paired_per_round;
  long held = 0;                        ///< readings without a label at the end
  long merged = 0, dropped = 0;         ///< landmarks merged into another, dropped
  long flips_tried = 0, flips_kept = 0; ///< chain flipping over tracks
  long ambiguous_held = 0;              ///< readings held by the ambiguity sweep
  long ambiguity_alternatives_tried = 0;  ///< relabellings it evaluated
  long visit_flips_tried = 0, visit_flips_kept = 0;  ///< and over visits
};

/// A label naming a landmark not in the map (one the online run removed) counts as held.
/// Throws std::invalid_argument when the labels do not match the scans or an option is
/// out of range.
MrclamRefinementResult refine_mrclam_associations(const MrclamRefinementInput& input,
                                                  const MrclamRefinementOptions& options = {});

}  // namespace ekfslam::pipelines
